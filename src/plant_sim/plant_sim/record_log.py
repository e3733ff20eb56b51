"""planer-record-csv OUT.csv [--count N] [--wait-s S]: record /spindle/sample as a replay log.

Whatever publishes the samples (a hardware driver, spindle_plant, or replay itself) is written in
the format ``replay`` plays (``plant_sim.replay``): one row per sample, its stamp as time_s.  Samples
are taken in arrival order; a gap in sample_index is counted and reported, and a sample older than
the last one written is dropped (replay needs strictly increasing time).  The log is written at the
end, atomically: a run that fails or records nothing leaves no file (an old one stays as it was).
"""
import os
import sys
import tempfile
from types import SimpleNamespace

from planer_msgs.msg import SpindleSample
from planer_tools import contract
from planer_tools.cli import OneLineArgumentParser, fail, finite_seconds_problem, output_path_problem
from planer_tools.graph import first_source_subscription, tool_node

from .replay import write_log

PROG = "planer-record-csv"


def _parser():
    p = OneLineArgumentParser(prog=PROG, description="Record /spindle/sample as a CSV log that replay plays.")
    p.add_argument("out", metavar="OUT.csv", help="log file to write")
    p.add_argument("--count", type=int, default=5000, help="samples to record (default 5000)")
    p.add_argument("--wait-s", type=float, default=10.0, help="give up if no sample arrives within S seconds")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.count < 2:
        return fail(PROG, f"--count {args.count}: expected >= 2 samples")
    if problem := finite_seconds_problem("--wait-s", args.wait_s, 3600.0):
        return fail(PROG, problem)
    if problem := output_path_problem("OUT.csv", args.out, "a CSV file name"):
        return fail(PROG, problem)
    rows, state = [], {"gaps": 0, "dropped": 0, "last_index": None}

    def on_sample(s: SpindleSample):
        t = s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec
        if rows and t <= rows[-1].time_s:
            state["dropped"] += 1
            return
        if state["last_index"] is not None and s.sample_index != state["last_index"] + 1:
            state["gaps"] += 1
        state["last_index"] = s.sample_index
        rows.append(SimpleNamespace(time_s=t, encoder_count=s.encoder_count, index_seen=s.index_seen,
                                    eddy_a_um=s.eddy_a_um, eddy_b_um=s.eddy_b_um, rpm=s.spindle_speed_rpm))

    with tool_node("planer_record_csv") as (node, executor):
        first_source_subscription(node, SpindleSample, contract.SPINDLE_SAMPLE, on_sample,
                                  contract.with_depth(contract.CONTROL_STREAM, 1000))
        waited = 0.0
        while len(rows) < args.count:
            before = len(rows)
            executor.spin_once(timeout_sec=0.1)
            waited = 0.0 if len(rows) > before else waited + 0.1
            if waited >= args.wait_s:
                if not rows:
                    return fail(PROG, f"no sample on {contract.SPINDLE_SAMPLE} within {args.wait_s:g} s")
                break
    if not rows:                          # interrupted before the first sample
        return fail(PROG, f"no sample recorded from {contract.SPINDLE_SAMPLE}; {args.out} not written")
    try:
        _write_atomically(args.out, rows)
    except OSError as exc:
        return fail(PROG, f"{args.out}: cannot write ({exc.strerror or exc}); expected a writable path")
    print(f"{PROG}: wrote {len(rows)} samples to {args.out} ({state['gaps']} gaps in sample_index, "
          f"{state['dropped']} out-of-order samples dropped)", file=sys.stderr)
    return 0


def _write_atomically(path: str, rows) -> None:
    """The whole log or nothing at ``path``: written beside it, then renamed over it."""
    fd, tmp = tempfile.mkstemp(prefix=".planer-record-", suffix=".csv", dir=os.path.dirname(os.path.abspath(path)))
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)     # as open() would have made it, not mkstemp's 0600
        write_log(tmp, rows)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


if __name__ == "__main__":
    sys.exit(main())
