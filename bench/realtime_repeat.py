"""The same real-time run N times in a row, each figure kept: how repeatable real time is at one policy.

Runs ``planer-machine tracking --rpm R --realtime --processes --load L --json --quiet`` (identification in
real time included, the default horizon and the default scheduling policy unless ``--rt-priority``) ``--runs``
times, one after the other, and the lock-step run of the same scenario once (``planer-machine tracking --rpm
R --json``) as the baseline.  Per run: the tracking error (eq. 8.2, average over the knives), its ratio to
lock-step, the driver's and the controller's watchdog trips, the fresh / predicted / held / zero periods of
the settle-and-measure window, the command latency p99, the identification's fit, and the host's CPU pressure
over the run (``planer_bringup.host_load``: the share of the run during which a runnable task waited for a
core).  A run that fails (the CLI's exit status and last line) is a row too, not an abort.

One progress line on stderr per run.  The result names the commit, the date, the host's cores and the command.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from planer_bringup.host_load import CpuPressure
from planer_tools.provenance import provenance

from benchlib import emit


def _cli(args: list) -> tuple[int, dict | None, str]:
    p = subprocess.run(["planer-machine", *args], capture_output=True, text=True)
    try:
        out = json.loads(p.stdout) if p.returncode == 0 else None
    except json.JSONDecodeError:
        out = None
    last = (p.stderr.strip().splitlines() or [""])[-1]
    return p.returncode, out, last


def _row(i: int, rc: int, out: dict | None, err: str, baseline_pct: float, pressure: dict) -> dict:
    row = {"run": i, "exit_status": rc, **pressure}
    if out is None:
        row["error"] = err
        return row
    win = out["deadline_settle_and_measure"]
    whole = out["deadline"]
    pct = float(out["average_error_pct"])
    row.update({"average_error_pct": round(pct, 4), "ratio_to_lockstep": round(pct / baseline_pct, 3),
                "driver_watchdog_trips": win["driver_watchdog_trips"],
                "controller_watchdog_trips": win["controller_watchdog_trips"],
                "trips_whole_run": whole["driver_watchdog_trips"] + whole["controller_watchdog_trips"],
                **{k: win[k] for k in ("fresh", "predicted", "held", "zero", "late")},
                "latency_p99_us": whole.get("latency_p99_us"),
                "identification": out.get("identification", {}).get("message")})
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--rpm", type=float, default=3000.0, help="spindle speed [rpm]")
    p.add_argument("--runs", type=int, default=10, help="consecutive real-time runs")
    p.add_argument("--load", type=int, default=2, help="busy processes beside each run (--load of the CLI)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_RR priority (0: the default policy)")
    p.add_argument("--bar", type=float, default=1.25, help="the ratio to lock-step a run must not exceed")
    p.add_argument("--out", help="also write the JSON here")
    a = p.parse_args(argv)
    if a.runs < 1 or a.load < 0 or not 600.0 <= a.rpm <= 6000.0:
        raise SystemExit(f"realtime_repeat: --runs {a.runs} --load {a.load} --rpm {a.rpm}: expected runs >= 1, "
                         "load >= 0, rpm 600..6000")
    start = time.perf_counter()
    rc, base, err = _cli(["tracking", "--rpm", str(a.rpm), "--json", "--quiet"])
    if base is None:
        raise SystemExit(f"realtime_repeat: the lock-step baseline failed: {err}")
    baseline = float(base["average_error_pct"])
    args = ["tracking", "--rpm", str(a.rpm), "--realtime", "--processes", "--load", str(a.load), "--json",
            "--quiet"] + (["--rt-priority", str(a.rt_priority)] if a.rt_priority else [])
    rows = []
    for i in range(1, a.runs + 1):
        with CpuPressure() as pressure:
            rc, out, err = _cli(args)
        rows.append(_row(i, rc, out, err, baseline, pressure.result()))
        r = rows[-1]
        said = (f"{r['average_error_pct']:.3f} % ({r['ratio_to_lockstep']:.2f}x lock-step), trips "
                f"{r['driver_watchdog_trips']} + {r['controller_watchdog_trips']}, CPU pressure "
                f"{r['cpu_pressure_some_pct']} %") if "error" not in r else f"failed: {r['error']}"
        print(f"realtime_repeat: run {i}/{a.runs}: {said}", file=sys.stderr, flush=True)
    good = [r for r in rows if "error" not in r]
    within = [r for r in good if r["ratio_to_lockstep"] <= a.bar and r["driver_watchdog_trips"] == 0
              and r["controller_watchdog_trips"] == 0]
    command = "tools/with-env python bench/realtime_repeat.py " + " ".join(argv if argv is not None else sys.argv[1:])
    doc = {"provenance": provenance(command.strip(), cwd=os.path.dirname(os.path.abspath(__file__))),
           "seconds": round(time.perf_counter() - start, 1), "command": "planer-machine " + " ".join(args),
           "lockstep_average_error_pct": round(baseline, 4), "bar_ratio": a.bar, "runs": rows,
           "summary": {"runs": len(rows), "failed": len(rows) - len(good), "within_bar_without_trip": len(within),
                       "median_pct": round(statistics.median(r["average_error_pct"] for r in good), 4) if good
                       else None,
                       "worst_ratio": max((r["ratio_to_lockstep"] for r in good), default=None)}}
    emit(doc, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
