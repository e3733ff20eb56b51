"""A controller process stalled for 30 ms (SIGSTOP/SIGCONT) in the middle of tracking leaves the cut unchanged
within the noise and trips no watchdog when the command horizon covers it (issue 15's must-show test).

Slow system test (~40 s): tracking at 3000 rpm in real time, spindle_plant and lqg_controller each in its own
process (``realtime.run_realtime``), load 0, gains from a knowledge base (lock-step identification, as
bench/bench_realtime.py does); 5 stalls of 30 ms spread over a 150-revolution (3 s) measure window.  The
plant and the controller run at SCHED_RR 20 where this user may (``--rt-priority``), so that what the test
sees is the stalls', not the rest of the machine's scheduling; otherwise at the default policy.
"""
import pytest

from planer_bringup import realtime, scenarios
from planer_bringup.graph_runner import usable_rt_priority

pytestmark = pytest.mark.realtime

RPM = 3000.0
MEASURE_REVS = 150          # 3 s at 3000 rpm: holds 5 stalls after the plant report that opens the window
STALLS, STALL_MS = 5, 30.0
COVERED = 25                # predicted periods a 30 ms stall gives at least (some of it passes before a miss)
RT_PRIORITY = usable_rt_priority(20)


@pytest.fixture(scope="module")
def kb_path(tmp_path_factory):
    ident = scenarios.identify_on_machine("rig", seed=0)
    return realtime.save_gains(ident, str(tmp_path_factory.mktemp("kb") / "gains.yaml"), RPM)


def _track(kb_path, horizon, stalls):
    out = realtime.run_realtime("tracking", RPM, 0, horizon, 0, kb_path=kb_path, measure_revs=MEASURE_REVS,
                                stalls=stalls, stall_controller_ms=STALL_MS if stalls else 0.0,
                                rt_priority=RT_PRIORITY)
    print(f"horizon {horizon}, {stalls} stalls: {out['average_error_pct']:.3f} %, settle+measure "
          f"{out['deadline_settle_and_measure']}, stalls {out.get('stalls')}")     # seen with pytest -s
    return out


def test_stalled_controller_is_covered_by_the_horizon(kb_path):
    """Slow (two real-time runs across processes, 150 revolutions each after settling: wall clock by its
    nature)."""
    plain = _track(kb_path, 50, 0)
    stalled = _track(kb_path, 50, STALLS)
    s, phase = stalled["stalls"], stalled["deadline_settle_and_measure"]
    assert "stalls" not in plain
    assert s["count"] == STALLS and len(s["stopped_ms"]) == STALLS and min(s["stopped_ms"]) >= STALL_MS
    # the stalls happened and the horizon filled them (an unstalled run has some predicted periods too, on a
    # busy machine tens to a couple of hundred in 3 s, so this alone does not prove the stops: stopped_ms does)
    assert s["measure_counters"]["predicted"] >= STALLS * COVERED, s
    # what the stalls themselves cost beyond the machine's own misses (the unstalled run, same load): on a
    # quiet machine none; a loaded one can miss even the 50 ms horizon now and then, stalls or not
    base = plain["deadline_settle_and_measure"]
    uncovered = phase["zero"] + phase["held"] - (base["zero"] + base["held"])
    assert uncovered <= STALLS * COVERED // 10, (phase, base)       # at most a tenth of what the stalls needed
    trips = phase["driver_watchdog_trips"] + phase["controller_watchdog_trips"]
    assert trips <= base["driver_watchdog_trips"] + base["controller_watchdog_trips"], (phase, base)
    # The bound: 4 unstalled runs gave 0.32, 0.34, 0.40, 0.41 % (range 0.08 pp), 3 stalled ones 0.43, 0.47,
    # 0.48 % (about +0.1 pp); the same stalls without a horizon give ~12 %.  0.3 pp (or half the unstalled figure
    # if that is larger) is twice the largest stalled-unstalled difference seen and 40 times below the failure.
    a, b = plain["average_error_pct"], stalled["average_error_pct"]
    assert abs(b - a) < max(0.3, 0.5 * a), (a, b)


def test_without_a_horizon_the_same_stalls_trip(kb_path):
    out = _track(kb_path, 0, STALLS)
    phase = out["deadline_settle_and_measure"]
    assert out["stalls"]["measure_counters"]["predicted"] == 0
    assert phase["driver_watchdog_trips"] > 0 or phase["zero"] > 0, phase
