"""One scenario on the four back-ends: in-process, the graph in one process, one process per node, real time.

Tracking of the Table 8.1 pulses at 3000 rpm, 20 revolutions measured after the settling (the plant, reference
and controller of ``realtime.node_specs``; ``scenarios.run_tracking`` builds the same in-process), every
back-end with the one model the in-process sweep identified (given to ``lqg_controller`` through a knowledge
base), so that they differ in transport and clock only: the same driver core, simulator, hold, ground truth and
evaluator (docs/architecture.md, "In-process, graph, processes, real time").

Slow system test (~70 s): six in-process runs (the spread over seeds), two lock-step graph runs, one
lock-step run across processes and one in real time, each bringing up its nodes.  Marked ``realtime``: its
real-time run must not share the cores with the other tiers.
"""
import math

import pytest

from planer_bringup import realtime, scenarios

pytestmark = pytest.mark.realtime

RPM = 3000.0
SEEDS = range(6)


@pytest.fixture(scope="module")
def model_and_kb(tmp_path_factory):
    ident = scenarios.identify_on_machine("rig", seed=0)
    return ident, realtime.save_gains(ident, str(tmp_path_factory.mktemp("kb") / "gains.yaml"), RPM)


def _graph(kb, seed, mode, processes):
    out = realtime.run_realtime("tracking", RPM, seed, realtime.DEFAULT_HORIZON, 0, kb_path=kb, mode=mode,
                                processes=processes)
    print(f"{mode}, processes {processes}, seed {seed}: {out['average_error_pct']:.4f} %, {out['deadline']}")
    return out


def test_tracking_agrees_on_all_four_backends(model_and_kb):
    """Slow (ten tracking runs, four bring-ups of the nodes: see the module docstring)."""
    ident, kb = model_and_kb
    spread = [scenarios.run_tracking(RPM, "rig", seed, ident)["average_error_pct"] for seed in SEEDS]
    lo, hi = min(spread), max(spread)
    width = hi - lo
    print(f"in-process over seeds {list(SEEDS)}: {[round(v, 4) for v in spread]} %")
    graph = [_graph(kb, seed, "lockstep", False) for seed in (0, 1)]
    processes = _graph(kb, 0, "lockstep", True)
    rt = _graph(kb, 0, "realtime", True)
    # lock-step: simulated time; across processes the same samples and answers as in one process
    for out in (*graph, processes):
        d = out["deadline"]
        assert d["fresh"] == d["samples"] - 1 and d["zero"] == 0 and d["driver_watchdog_trips"] == 0, d
        assert lo - 0.5 * width <= out["average_error_pct"] <= hi + 0.5 * width, (out["average_error_pct"], spread)
    assert math.isclose(processes["average_error_pct"], graph[0]["average_error_pct"], rel_tol=1e-9)
    # real time: late answers are replaced by the horizon's predictions (a busy core makes more of them)
    assert rt["average_error_pct"] <= hi + RT_MARGIN_PCT, (rt["average_error_pct"], spread, rt["deadline"])


RT_MARGIN_PCT = 0.3
