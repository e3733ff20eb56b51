"""``cutting`` in real time compensates with the dial gauge's run-outs, and names the exact-run-out oracle beside.

Slow system test (~25 s): 1000 rpm, spindle_plant (mode realtime) and lqg_controller each in its own process
(``realtime.run_realtime``), load 0, gains from a knowledge base (lock-step identification, as
bench/bench_realtime.py does).  Seen by hand (seed 0, Identify in real time, load 0): width SD 0.4008 mm
uncompensated, 0.0891 mm with the dial gauge's readings (0, -11, 0, 0 um for the true 0, -12, -2, 1 um), 0.0007 mm
with the exact run-outs; the lock-step ``cutting``: 0.40 / about 0.09 / under 0.01 mm.
"""
import pytest

from planer_bringup import realtime, scenarios
from planer_bringup.cutting import ORACLE, TABLE_8_7_CUTTERHEAD, static_measurement

pytestmark = pytest.mark.realtime

RPM = 1000.0


@pytest.fixture(scope="module")
def cut(tmp_path_factory):
    ident = scenarios.identify_on_machine("rig", seed=0)
    kb = realtime.save_gains(ident, str(tmp_path_factory.mktemp("kb") / "gains.yaml"), RPM)
    out = realtime.run_realtime("cutting", RPM, 0, 50, 0, kb_path=kb)
    print({k: out[k]["width_sd_mm"] for k in ("uncompensated", "compensated", ORACLE)})   # seen with pytest -s
    return out


def test_realtime_cutting_compensates_with_the_dial_gauge(cut):
    """Slow (the module's ``cut``: identification and three cuts in real time across processes, about
    40 s of wall clock by its nature)."""
    static = static_measurement(TABLE_8_7_CUTTERHEAD, 0)
    assert cut["static_measurement"] == static and static["instrument"] == "dial gauge"
    assert cut["reference_um"] == static["measured_runout_um"] != list(TABLE_8_7_CUTTERHEAD.runout_um)
    assert cut["true_runout_um"] == list(TABLE_8_7_CUTTERHEAD.runout_um)
    assert "static_runout_um" not in cut              # the old name, which carried the exact run-outs
    unc, comp, oracle = cut["uncompensated"], cut["compensated"], cut[ORACLE]
    for o in (unc, comp, oracle):
        assert o["marks"] == o["expected_marks"] == 12 and o["visible_knives"] == [1, 2, 3, 4]
    # the gauge's up to 2.5 um reading errors leave about 0.09 mm (lock-step and real time alike); the oracle
    # under 0.01 mm; uncompensated 0.40 mm
    assert unc["width_sd_mm"] == pytest.approx(0.40, abs=0.02)
    assert 0.03 < comp["width_sd_mm"] < 0.2
    assert oracle["width_sd_mm"] < 0.02 and oracle["width_sd_mm"] < 0.5 * comp["width_sd_mm"]
    assert oracle["reference_um"] == list(TABLE_8_7_CUTTERHEAD.runout_um) and oracle["reference_revision"] >= 2
    assert "oracle" in oracle["note"]
