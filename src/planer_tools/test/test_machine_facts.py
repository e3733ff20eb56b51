"""The machine facts module and the launch parameter files say what the thesis tables say."""
import math
from pathlib import Path

import pytest
import yaml

from planer_tools import machine_facts as mf
from planer_tools import thesis_reference

pytestmark = pytest.mark.unit

CONFIG = Path(__file__).resolve().parents[2] / "planer_bringup" / "config"


def test_facts_are_the_thesis_tables():
    assert mf.TABLE_8_7_KNIFE_COUNTS == tuple(thesis_reference.table("table_8_7_four_knife")["knife_counts"])
    assert mf.TABLE_8_6_KNIFE_COUNTS == tuple(thesis_reference.table("table_8_6_two_knife")["knife_counts"])
    assert mf.CUTTERHEAD_RADIUS_MM == thesis_reference.table("table_8_7_four_knife")["diameter_mm"] / 2
    assert mf.CUTTERHEAD_RADIUS_MM == thesis_reference.table("table_8_6_two_knife")["diameter_mm"] / 2
    assert mf.ENCODER_COUNTS_PER_REV == thesis_reference.table("rig")["encoder_counts_per_rev"]
    assert mf.TWO_PI == 2 * math.pi


@pytest.mark.parametrize("name, counts", [("table_8_7_machine.yaml", mf.TABLE_8_7_KNIFE_COUNTS),
                                          ("table_8_6_two_knife.yaml", mf.TABLE_8_6_KNIFE_COUNTS)])
def test_parameter_files_repeat_the_facts(name, counts):
    shared = yaml.safe_load((CONFIG / name).read_text())["/**"]["ros__parameters"]
    assert tuple(shared["knife_positions_counts"]) == counts
    assert shared["knife_radius_mm"] == mf.CUTTERHEAD_RADIUS_MM
