"""make bench: run every bench/bench_*.py, each in its own process, and collect one JSON document."""
import argparse
import json
import pathlib
import subprocess
import sys
import time

from planer_tools.provenance import provenance

HERE = pathlib.Path(__file__).resolve().parent


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="out/bench.json")
    p.add_argument("--only", help="comma-separated bench names (e.g. surface,plant_loop)")
    args = p.parse_args()
    names = sorted(f.stem[len("bench_"):] for f in HERE.glob("bench_*.py"))  # soak.py: `make soak`
    if args.only:
        wanted = args.only.split(",")
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            print(f"run_all: unknown bench {','.join(unknown)} (known: {','.join(names)})", file=sys.stderr)
            return 2
        names = [n for n in names if n in wanted]
    results = {}
    failed = []
    for name in names:
        print(f"bench: {name} ...", file=sys.stderr, flush=True)
        start = time.monotonic()
        proc = subprocess.run([sys.executable, str(HERE / f"bench_{name}.py")], stdout=subprocess.PIPE, text=True)
        if proc.returncode != 0:
            failed.append(name)
            results[name] = {"error": f"exit {proc.returncode}"}
            continue
        results[name] = json.loads(proc.stdout)
        print(f"bench: {name} done in {time.monotonic() - start:.0f} s", file=sys.stderr)
    results["provenance"] = provenance("make bench" if not args.only else None)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    print(f"bench: wrote {out}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
