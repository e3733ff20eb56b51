"""docs/results.md from the JSON that `make demo`, `make bench` and `make soak` write (`make results`).

    python -m planer_bringup.results --demo out/demo.json --bench out/bench.json --soak out/soak.json \
        --out docs/results.md

Plain Python (no rclpy, no numpy), so it runs before anything is built. Each input renders one section
(``## Demo``, ``## Benchmarks``, ``## Soak``) headed by the file it came from and when that file was
written, with its provenance (commit, date, host cores, command: ``planer_tools.provenance``). An input that
is missing is named on stderr and its section is kept from the previous ``--out`` file, if it has one; the
section ``## Measured by hand`` (figures no JSON carries, each with its commit, date, cores and command) is
always carried over as it is. A malformed input is one line on stderr and exit 2, and nothing is written.

Stale figures: a JSON whose commit is older than the last commit that changed the files it measures (the
code under ``src`` but its tests, and ``bench``) is refused in one line, exit 2, unless ``--stale-ok``; then
its section says it is stale and why. A kept section whose commit is older is marked stale the same way.
"""
from __future__ import annotations

import argparse
import datetime as dt
import pathlib
import sys

from .results_doc import Doc, ResultsError, fmt
from .results_provenance import provenance_line, recorded_commit, staleness
from .results_sections import RENDER

HAND_HEADING = "## Measured by hand"
SECTIONS = ("demo", "bench", "soak")
HEADINGS = {"demo": "## Demo", "bench": "## Benchmarks", "soak": "## Soak"}
MAKE = {"demo": "make demo", "bench": "make bench", "soak": "make soak"}
STALE_MARK = "**Stale:**"


def split_sections(text: str) -> dict[str, str]:
    """The previous document's ``## `` sections by heading line, each with its text up to the next one."""
    sections, heading, lines = {}, None, []
    for line in text.splitlines():
        if line.startswith("## "):
            if heading:
                sections[heading] = "\n".join(lines).rstrip() + "\n"
            heading, lines = line.rstrip(), [line]
        elif heading:
            lines.append(line)
    if heading:
        sections[heading] = "\n".join(lines).rstrip() + "\n"
    return sections


def _mark_kept(section: str, repo: pathlib.Path) -> str:
    """A kept section, marked stale when its recorded commit is older than the code (once)."""
    lines = section.splitlines()
    if len(lines) < 3 or any(line.startswith(STALE_MARK) for line in lines):
        return section
    why = staleness(recorded_commit(lines[2]), repo)
    if why is None:
        return section
    return "\n".join(lines[:3] + ["", f"{STALE_MARK} {why}."] + lines[3:]) + "\n"


def render(inputs: dict[str, pathlib.Path | None], previous: str = "", now: dt.datetime | None = None,
           repo: pathlib.Path = pathlib.Path("."), stale_ok: bool = False) -> tuple[str, list[str]]:
    """The document and the notes to print (missing inputs).

    Raises ``ResultsError`` on a malformed input, and on a stale one (see the module) unless ``stale_ok``.
    """
    now = now or dt.datetime.now(dt.timezone.utc)
    old = split_sections(previous)
    parts, used, kept, notes = [], [], [], []
    for key in SECTIONS:
        path = inputs.get(key)
        heading = HEADINGS[key]
        if path is not None and path.is_file():
            # demo.json is rounded once by the demo (as out/report.md prints it); bench timings are not
            doc = Doc(path, str if key == "demo" else fmt)
            prov = doc.data.get("provenance")
            why = staleness(prov.get("commit") if isinstance(prov, dict) else None, repo)
            if why is not None and not stale_ok:
                raise ResultsError(f"{path} is stale: {why}; run `{MAKE[key]}` again, or render it marked stale "
                                   f"with --stale-ok (make results STALE_OK=1)")
            head = [heading, "", provenance_line(path, prov), ""]
            if why is not None:
                head += [f"{STALE_MARK} {why}.", ""]
            parts.append("\n".join(head + RENDER[key](doc)).rstrip() + "\n")
            used.append(f"`{path}`")
        else:
            if heading in old:
                parts.append(_mark_kept(old[heading], repo))
                kept.append(heading[3:])
            if path is not None:
                what = f"kept the previous {heading[3:]} section" if heading in old else f"no {heading[3:]} section"
                notes.append(f"results: {path} is missing (`{MAKE[key]}` writes it); {what}")
    if HAND_HEADING in old:
        parts.append(old[HAND_HEADING])
    stamp = now.strftime("%Y-%m-%d %H:%M UTC")
    source = ", ".join(used) if used else "no input file"
    line = f"Generated {stamp} by `make results` (`python -m planer_bringup.results`) from {source}"
    line += f"; kept from the previous version: {', '.join(kept)}." if kept else "."
    head = ["# Measured results", "", line,
            f"Every section but \"{HAND_HEADING[3:]}\" is rewritten from the JSON; edit that one by hand.", ""]
    return "\n".join(head) + "\n" + "\n".join(parts), notes


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m planer_bringup.results", description=__doc__.splitlines()[0])
    ap.add_argument("--demo", type=pathlib.Path, help="out/demo.json (make demo)")
    ap.add_argument("--bench", type=pathlib.Path, help="out/bench.json (make bench)")
    ap.add_argument("--soak", type=pathlib.Path, help="out/soak.json (make soak)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/results.md"))
    ap.add_argument("--stale-ok", action="store_true",
                    help="render a JSON older than the code it measures, its section marked stale")
    args = ap.parse_args(argv)
    previous = args.out.read_text() if args.out.is_file() else ""
    try:
        text, notes = render({"demo": args.demo, "bench": args.bench, "soak": args.soak}, previous,
                             stale_ok=args.stale_ok)
    except ResultsError as exc:
        print(f"results: {exc}", file=sys.stderr)
        return 2
    for note in notes:
        print(note, file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"results: wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
