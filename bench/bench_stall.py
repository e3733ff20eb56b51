"""A 300 ms controller stall during a 1 % speed step, imbalance cancellation, in simulated time.

For each speed and plant seed: the vibration during and after the stall against the uncontrolled
level, with the driver's envelope (``rules``) and without it (the rule before it), from
``planer_bringup.stall_envelope`` (deterministic: lock-step, the controller simply not answering).
The result names the commit, the date and the host's cores (docs/envelope.md shows a run).
"""
import argparse
import os
import sys
import time

from planer_bringup import scenarios
from planer_bringup.stall_envelope import run_stall
from planer_tools.provenance import provenance

from benchlib import emit


def _numbers(text: str, kind, what: str) -> list:
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"bench_stall: --{what} {text!r}: expected comma-separated numbers") from None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--rpm", default="3000,5000", help="spindle speeds [rpm], comma-separated")
    p.add_argument("--seeds", default="0", help="plant seeds (sensor noise), comma-separated")
    p.add_argument("--stall-periods", type=int, default=300, help="samples the controller does not answer")
    p.add_argument("--step-pct", type=float, default=1.0, help="speed step at the stall's first sample [%%]")
    p.add_argument("--out", help="also write the JSON here")
    a = p.parse_args(argv)
    speeds, seeds = _numbers(a.rpm, float, "rpm"), _numbers(a.seeds, int, "seeds")
    if not speeds or any(not 600.0 <= r <= 6000.0 / (1 + 0.01 * abs(a.step_pct)) for r in speeds):
        raise SystemExit(f"bench_stall: --rpm {a.rpm!r}: expected speeds of 600..6000 rpm (after the step)")
    if a.stall_periods < 1:
        raise SystemExit(f"bench_stall: --stall-periods {a.stall_periods}: expected >= 1")
    start = time.perf_counter()
    model = scenarios.identify_on_machine("rig", 0)
    rows = [run_stall(rpm, model, rules, seed, a.stall_periods, a.step_pct)
            for rpm in speeds for seed in seeds for rules in (True, False)]
    command = "tools/with-env python bench/bench_stall.py " + " ".join(argv if argv is not None else sys.argv[1:])
    doc = {"provenance": provenance(command.strip(), cwd=os.path.dirname(os.path.abspath(__file__))),
           "seconds": round(time.perf_counter() - start, 1), "runs": rows}
    emit(doc, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
