"""diagnostics.rate_level: a loop rate off its expected one warns only where the rate is judged."""
import math

from planer_tools import diagnostics as diag
import pytest

pytestmark = pytest.mark.unit


def test_a_rate_off_by_more_than_the_tolerance_warns_only_when_judged():
    assert diag.rate_level(1000.0, 1000.0, judge=True) == diag.OK
    assert diag.rate_level(1090.0, 1000.0, judge=True) == diag.OK
    assert diag.rate_level(880.0, 1000.0, judge=True) == diag.WARN
    assert diag.rate_level(0.0, 30.0, judge=True) == diag.WARN
    assert diag.rate_level(0.0, 30.0, judge=False) == diag.OK          # lock-step: reported, never judged
    assert diag.rate_level(25.0, 30.0, judge=True, tolerance=0.2) == diag.OK
    assert diag.rate_level(math.nan, 30.0, judge=True) == diag.OK      # nothing measured yet
