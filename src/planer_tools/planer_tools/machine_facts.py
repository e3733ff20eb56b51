"""Facts of the thesis machine that code needs as defaults, in one place (plain Python, no ROS).

The rig of chapters 7-8: a 2000-count spindle encoder with an index pulse (section 7.5.3), a 120 mm
cutterhead (Tables 8.6 and 8.7: knife cutting radius 60 mm) and the encoder counts at which each
knife is lowest (Table 8.7 four-knife, Table 8.6 two-knife); the actuators' rated range, the
cutterhead-to-probe ratio of Table 6.1 and the probes' angle of eq. 6.1.  Nodes declare these as parameter
defaults and the launch files' parameter files (``planer_bringup/config/*.yaml``) repeat them;
``test_machine_facts`` checks both against ``planer_tools/data/thesis-tables.json``.  Tests that
compare with the thesis read the tables (``thesis_reference``), not this module.
"""
import math

__all__ = ["TWO_PI", "ENCODER_COUNTS_PER_REV", "CUTTERHEAD_RADIUS_MM", "TABLE_8_7_KNIFE_COUNTS",
           "TABLE_8_6_KNIFE_COUNTS", "ACTUATOR_LIMIT_V", "CUTTERHEAD_RATIO", "SENSOR_ANGLE_RAD",
           "knife_positions_problem"]

TWO_PI = 2.0 * math.pi
ENCODER_COUNTS_PER_REV = 2000                       # section 7.5.3
CUTTERHEAD_RADIUS_MM = 60.0                         # Tables 8.6-8.7: 120 mm diameter
TABLE_8_7_KNIFE_COUNTS = (60, 560, 1060, 1560)      # encoder count at which each knife is lowest
TABLE_8_6_KNIFE_COUNTS = (83, 1084)
ACTUATOR_LIMIT_V = 150.0                            # section 6.3: 0-150 V per actuator, +-150 V signed
CUTTERHEAD_RATIO = 1.26                             # Table 6.1: DTI at the cutterhead / probe at the front bearing
SENSOR_ANGLE_RAD = math.pi / 4                      # section 6.1: probes 45 deg from the actuator axes (eq. 6.1)


def knife_positions_problem(counts, counts_per_rev: int = ENCODER_COUNTS_PER_REV) -> str | None:
    """Why ``knife_positions_counts`` cannot place the knives, or None (one check for every node that
    takes the parameter): distinct encoder counts within a revolution, at least one."""
    counts = list(counts)
    if not counts or len(set(counts)) != len(counts) or any(not 0 <= c < counts_per_rev for c in counts):
        return (f"parameter knife_positions_counts = {counts}: expected distinct encoder counts "
                f"0..{counts_per_rev - 1}, one per knife")
    return None
