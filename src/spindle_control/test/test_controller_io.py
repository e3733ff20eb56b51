"""Sample/Command/Mode: the controller's per-sample boundary and the status message's mode codes."""
import dataclasses

import pytest

from planer_msgs.msg import ControllerStatus as ControllerStatusMsg
from spindle_control.controller import Command, Mode, Sample
from spindle_control.ros_conversions import MODE_CODES

pytestmark = pytest.mark.unit


def test_mode_values_are_the_status_message_codes():
    for mode in Mode:
        assert mode.value == getattr(ControllerStatusMsg, f"MODE_{mode.name}") == MODE_CODES[mode]
    assert str(Mode.TRACKING) == "tracking"


def test_sample_is_frozen_and_command_carries_the_answered_index():
    s = Sample(7, 100, True, 0.0, 0.0, 3000.0, 0.007)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.sample_index = 8
    c = Command(7, -1.0, 1.0, False)
    assert (c.sample_index, c.voltage_b_v, c.voltage_d_v, c.saturated) == (7, -1.0, 1.0, False)
