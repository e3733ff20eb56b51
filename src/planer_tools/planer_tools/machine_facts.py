"""Facts of the thesis machine that code needs as defaults, in one place (plain Python, no ROS).

The rig of chapters 7-8: a 2000-count spindle encoder with an index pulse (section 7.5.3), a 120 mm
cutterhead (Tables 8.6 and 8.7: knife cutting radius 60 mm) and the encoder counts at which each
knife is lowest (Table 8.7 four-knife, Table 8.6 two-knife).  Nodes declare these as parameter
defaults and the launch files' parameter files (``planer_bringup/config/*.yaml``) repeat them;
``test_machine_facts`` checks both against ``planer_tools/data/thesis-tables.json``.  Tests that
compare with the thesis read the tables (``thesis_reference``), not this module.
"""
import math

__all__ = ["TWO_PI", "ENCODER_COUNTS_PER_REV", "CUTTERHEAD_RADIUS_MM", "TABLE_8_7_KNIFE_COUNTS",
           "TABLE_8_6_KNIFE_COUNTS"]

TWO_PI = 2.0 * math.pi
ENCODER_COUNTS_PER_REV = 2000                       # section 7.5.3
CUTTERHEAD_RADIUS_MM = 60.0                         # Tables 8.6-8.7: 120 mm diameter
TABLE_8_7_KNIFE_COUNTS = (60, 560, 1060, 1560)      # encoder count at which each knife is lowest
TABLE_8_6_KNIFE_COUNTS = (83, 1084)
