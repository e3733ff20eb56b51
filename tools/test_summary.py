"""After `make test`: the 25 slowest tests over every tier's pass, and the tests over 30 s whose docstring
does not say why (read from the test's source with ast).

Usage: python tools/test_summary.py out/tests/*.json   (files written by pytest --durations-json)
"""
import ast
import json
import pathlib
import sys

SLOWEST = 25
SAYS_WHY_ABOVE_S = 30.0


def _docstring(nodeid: str) -> str | None:
    """The docstring of the test function a node id names (parameters and classes allowed)."""
    path, _, rest = nodeid.partition("::")
    name = rest.split("::")[-1].split("[")[0]
    try:
        tree = ast.parse(pathlib.Path(path).read_text())
    except (OSError, SyntaxError):
        return None
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.name == name:
            return ast.get_docstring(node)
    return None


def main(paths: list[str]) -> int:
    tests = {}
    for p in paths:
        try:
            tests.update(json.loads(pathlib.Path(p).read_text())["tests"])
        except (OSError, ValueError, KeyError) as exc:
            print(f"test summary: {p}: not a durations file ({exc})", file=sys.stderr)
    if not tests:
        return 0
    by_tier = {}
    for t in tests.values():
        n, s = by_tier.get(t["tier"], (0, 0.0))
        by_tier[t["tier"]] = (n + 1, s + t["duration_s"])
    print("\n" + "tests by tier (count, summed duration): "
          + ", ".join(f"{tier} {n} / {s:.0f} s" for tier, (n, s) in sorted(by_tier.items(), key=str)))
    print(f"the {SLOWEST} slowest tests:")
    ranked = sorted(tests.items(), key=lambda kv: -kv[1]["duration_s"])
    for nodeid, t in ranked[:SLOWEST]:
        print(f"  {t['duration_s']:7.1f} s  {t['tier'] or '?':8s} {nodeid}")
    silent = [nodeid for nodeid, t in ranked if t["duration_s"] > SAYS_WHY_ABOVE_S and not _docstring(nodeid)]
    for nodeid in silent:
        print(f"  over {SAYS_WHY_ABOVE_S:.0f} s with no docstring saying why: {nodeid}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
