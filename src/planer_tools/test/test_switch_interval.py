"""SwitchInterval: the process-wide thread switch interval is given back when the last real-time loop stops."""
import sys

import pytest

from planer_tools.node_main import SwitchInterval

pytestmark = pytest.mark.unit


def test_the_interval_is_shortened_while_held_and_given_back_by_the_last_holder():
    before = sys.getswitchinterval()
    try:
        SwitchInterval.hold(2e-4)
        SwitchInterval.hold(1e-3)                 # a second loop never lengthens it
        assert sys.getswitchinterval() == pytest.approx(2e-4, abs=2e-6)
        SwitchInterval.release()
        assert sys.getswitchinterval() == pytest.approx(2e-4, abs=2e-6)   # one loop still runs
        SwitchInterval.release()
        assert sys.getswitchinterval() == pytest.approx(before, abs=2e-6)
        SwitchInterval.release()                  # an extra release changes nothing
        assert sys.getswitchinterval() == pytest.approx(before, abs=2e-6)
    finally:
        sys.setswitchinterval(before)
        SwitchInterval._holders = 0
