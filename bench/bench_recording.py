"""What recording costs the real-time loop: missed deadlines with and without ``planer-record --all``.

The loop as users run it: spindle_plant in real time (this process) and lqg_controller in its own process
(identified gains from a knowledge base), 1 kHz, as in bench_controller_node.  The same run is repeated
with ``planer-record OUT --all`` as a third process (every topic: samples, commands, status,
diagnostics, rosout), alternating so that both see the same machine; medians over the repetitions and
the ratio to the baseline in the same run.  The recorder's own summary says whether it lost any
sample (gaps in sample_index).  2 cores: the figures are noisy, read the medians.
"""
import argparse
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench_controller_node import DOMAIN, identified_knowledge_base, run as run_loop
from benchlib import emit


def _recorded(out_dir: str) -> dict:
    """Messages per topic and /spindle/sample's sample_index gaps, read back from the bag."""
    from rosbags.highlevel import AnyReader
    from planer_tools.bag import sample_index_of
    from planer_tools.msg_types import typestore
    counts, indices = {}, []
    with AnyReader([pathlib.Path(out_dir)], default_typestore=typestore()) as reader:
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/spindle/sample":
                indices.append(sample_index_of(raw))      # that field alone, decoded by the definition
    gaps = int(np.count_nonzero(np.diff(np.sort(indices)) > 1)) if len(indices) > 1 else 0
    return {"messages": counts, "samples_recorded": len(indices), "sample_index_gaps": gaps}


def one(seconds: float, kb_path: str, record: bool) -> dict:
    recorder, tmp = None, None
    if record:
        tmp = tempfile.mkdtemp(prefix="planer-bench-bag-")
        out_dir = os.path.join(tmp, "bag")
        recorder = subprocess.Popen(["planer-record", out_dir, "--all"], stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, text=True,
                                    env=dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), PLANER_PROGRESS="off"))
        time.sleep(1.0)                       # the recorder up and discovering before the loop starts
    try:
        result = run_loop(2, seconds, kb_path)
    finally:
        if recorder is not None:
            recorder.send_signal(signal.SIGINT)
            try:
                _, err = recorder.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                recorder.kill()
                _, err = recorder.communicate()
            result["recorder_exit"] = recorder.returncode
            if recorder.returncode == 0:
                result.update(_recorded(out_dir))
            else:
                result["recorder_error"] = err.strip().splitlines()[-1:] or ["no output"]
            shutil.rmtree(tmp, ignore_errors=True)
    result["recording"] = record
    return result


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--out")
    args = p.parse_args(argv)
    kb_path = identified_knowledge_base(f"/tmp/planer-bench-kb-{os.getpid()}.yaml")
    runs = []
    try:
        for _ in range(args.repeat):
            for record in (False, True):
                runs.append(one(args.seconds, kb_path, record))
                print(f"recording={record}: missed {runs[-1]['missed_deadlines']} of {runs[-1]['samples']}, "
                      f"p99 {runs[-1]['p99_us']} us"
                      + (f", gaps {runs[-1].get('sample_index_gaps')}" if record else ""), file=sys.stderr)
    finally:
        os.unlink(kb_path)

    def median(key, record):
        vals = [r[key] for r in runs if r["recording"] is record and key in r]
        return float(np.median(vals)) if vals else None
    for r in runs:
        r["uncovered_periods"] = r["periods"]["held"] + r["periods"]["zero"]   # no fresh command, no horizon
    base, rec = median("missed_deadlines", False), median("missed_deadlines", True)
    summary = {"missed_deadlines_median": {"without_recorder": base, "with_recorder_all": rec},
               "missed_ratio_with_to_without": round((rec + 1) / (base + 1), 2) if rec is not None else None,
               "uncovered_periods_median": {"without_recorder": median("uncovered_periods", False),
                                            "with_recorder_all": median("uncovered_periods", True)},
               "p99_us_median": {"without_recorder": median("p99_us", False),
                                 "with_recorder_all": median("p99_us", True)},
               "recorder_sample_index_gaps": [r.get("sample_index_gaps") for r in runs if r["recording"]],
               "note": "missed = periods closed before their fresh command (the horizon covers most: "
                       "uncovered = held or 0 V periods); ratio = (missed with + 1) / (missed without + 1); "
                       "medians over the repetitions"}
    emit({"recording_overhead": {"summary": summary, "runs": runs}}, args.out, indent=2)
    print(json.dumps(summary), file=sys.stderr)


if __name__ == "__main__":
    main()
