"""One scenario on the four back-ends: in-process, the graph in one process, one process per node, real time.

Tracking of the Table 8.1 pulses at 3000 rpm, 20 revolutions measured after the settling (the plant, reference
and controller of ``realtime.node_specs``; ``scenarios.run_tracking`` builds the same in-process), every
back-end with the one model the in-process sweep identified (given to ``lqg_controller`` through a knowledge
base), so that they differ in transport and clock only: the same driver core, simulator, hold, ground truth and
evaluator (docs/architecture.md, "In-process, graph, processes, real time").  Lock-step runs are not
bit-identical across back-ends: on the graph the settling starts when the runner sees the controller track
(its status, 10 Hz of wall time, while the lock-step plant runs on), 0.2-1.3 s of tracking later than
in-process, and the learning's level and the probes' drift move with that (in-process seeds 0-5: 0.116-0.179 %
after 1.5 s of settling, 0.059-0.138 % after 2.5 s).  So the repeated runs that give the band vary the seed and
the settling: mean +- 3 standard deviations over ``SEEDS`` x ``SETTLE_S``.

Slow system test (~70 s): twelve in-process runs (the spread), two lock-step graph runs in one process, one
lock-step run across processes and one in real time, each bringing up its nodes.  Marked ``realtime``: its
real-time run must not share the cores with the other tiers; the plant and the controller run at SCHED_RR 20
where this user may (as ``test_realtime_stall``), otherwise at the default policy.
"""
import numpy as np
import pytest

from planer_bringup import realtime, scenarios
from planer_bringup.graph_runner import usable_rt_priority

pytestmark = pytest.mark.realtime

RPM = 3000.0
SEEDS = range(6)
SETTLE_S = (1.5, 2.5)       # the scenario's settling, and one as long as the graph's can be
BAND_SD = 3.0               # the band: the in-process mean +- 3 standard deviations over SEEDS x SETTLE_S
# Real time on top: a late answer is replaced by the horizon's prediction.  Measured at this commit (load
# average 8 on 2 cores from other work, SCHED_RR 20): 0.096, 0.111 and 0.137 % with half the periods
# predicted, against the in-process band above and the lock-step graph's 0.054-0.171 % (seeds 0-2, one process
# and processes); the real-time figures of docs/results.md sat up to 0.2 pp above the lock-step one.
RT_MARGIN_PCT = 0.2


@pytest.fixture(scope="module")
def model_and_kb(tmp_path_factory):
    ident = scenarios.identify_on_machine("rig", seed=0)
    return ident, realtime.save_gains(ident, str(tmp_path_factory.mktemp("kb") / "gains.yaml"), RPM)


def _graph(kb, seed, mode, processes):
    out = realtime.run_realtime("tracking", RPM, seed, realtime.DEFAULT_HORIZON, 0, kb_path=kb, mode=mode,
                                processes=processes, rt_priority=usable_rt_priority(20) if mode == "realtime" else 0)
    print(f"{mode}, processes {processes}, seed {seed}: {out['average_error_pct']:.4f} %, {out['deadline']}")
    return out


def test_tracking_agrees_on_all_four_backends(model_and_kb):
    """Slow (sixteen tracking runs, four bring-ups of the nodes: see the module docstring)."""
    ident, kb = model_and_kb
    spread = np.array([scenarios.run_tracking(RPM, "rig", seed, ident, settle_s=settle)["average_error_pct"]
                       for settle in SETTLE_S for seed in SEEDS])
    lo, hi = spread.mean() - BAND_SD * spread.std(ddof=1), spread.mean() + BAND_SD * spread.std(ddof=1)
    print(f"in-process over settling {SETTLE_S} s x seeds {list(SEEDS)}: {spread.round(4).tolist()} %, "
          f"band {lo:.4f}-{hi:.4f} %")
    lockstep = [_graph(kb, 0, "lockstep", False), _graph(kb, 1, "lockstep", False), _graph(kb, 0, "lockstep", True)]
    rt = _graph(kb, 0, "realtime", True)
    for out in lockstep:            # simulated time: every period closed by its own answer
        d = out["deadline"]
        assert d["predicted"] == d["held"] == d["driver_watchdog_trips"] == 0 and d["fresh"] >= d["samples"] - 2, d
        assert out["realtime"] is False
        assert lo <= out["average_error_pct"] <= hi, (out["average_error_pct"], spread)
    assert rt["realtime"] is True and rt["deadline"]["samples"] > 0
    assert lo <= rt["average_error_pct"] <= hi + RT_MARGIN_PCT, (rt["average_error_pct"], spread, rt["deadline"])
