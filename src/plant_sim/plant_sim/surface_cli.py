"""``planer-surface``: simulate a planed surface and print its cuttermarks.

Knives and revolutions are printed (and written to JSON) 1-based, as the thesis numbers them; this is
the one place the 0-based ``CutterMarks`` numbering is converted.

Exit status: 0 done; 2 bad input (one line on stderr naming what, where and what was
expected); 1 an output file could not be written or --png lacks matplotlib.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from fractions import Fraction

from planer_tools.cli import output_path_problem, png_path_problem, quiet_on_closed_pipe

from .ecat import (CuttingParams, CuttingParamsError, MODELS, PROFILE_TOLERANCE_UM,
                   simulate_surface)

PROG = "planer-surface"
MAX_KNIVES = 64

# Where each validated field comes from on the command line.
_FLAGS = {
    "radii_mm": "--radii-mm", "feed_mm_s": "--feed-mm-s", "rpm": "--rpm", "vib_um": "--vib-um",
    "vib_per_rev": "--vib-per-rev", "psi_rad": "--psi-rad", "depth_of_cut_um": "--depth-of-cut-um",
    "revs": "--revs", "profile_tolerance_um": "--profile-tolerance-um",
}


class InputError(Exception):
    """Bad command-line input, already phrased as 'where: what; expected ...'."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's default prints usage over several lines
        raise InputError(" ".join(message.split()))


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Simulate the surface left by a rotary planing cutterhead "
                "(thesis chapter 3: CAT eq. 3.4-3.9, ECAT eq. 3.10-3.25) and list its cuttermarks.")
    p.add_argument("--knives", required=True, metavar="N", help="number of knives N >= 1")
    p.add_argument("--radii-mm", required=True, metavar="R1,...,RN|R",
                   help="knife radii in mm, one per knife or one for all")
    p.add_argument("--feed-mm-s", required=True, metavar="V", help="feed speed in mm/s")
    p.add_argument("--rpm", required=True, metavar="W", help="spindle speed in rpm")
    p.add_argument("--revs", metavar="K",
                   help="revolutions to simulate (default: what the vibration pattern needs)")
    p.add_argument("--vib-um", default="0", metavar="D", help="vibration amplitude in um")
    p.add_argument("--vib-per-rev", default="1", metavar="F",
                   help="oscillations per revolution, e.g. 2, 1, 0.5 or 1/2 (once per 2 revs)")
    p.add_argument("--psi-rad", default=repr(-math.pi / 2), metavar="P",
                   help="imbalance position from the positive vertical axis in rad "
                        "(default -pi/2: knife 1 cuts at the cutterhead's highest point)")
    p.add_argument("--depth-of-cut-um", metavar="C", help="depth of cut in um (eq. 3.27)")
    p.add_argument("--model", default="ecat", choices=MODELS,
                   help="ecat: true trochoids (default); cat: circular arcs")
    p.add_argument("--profile-tolerance-um", default=str(PROFILE_TOLERANCE_UM), metavar="T",
                   help="max deviation of the sampled profile from the exact surface in um")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", metavar="FILE", help="write the profile as x_mm,height_um")
    p.add_argument("--png", metavar="FILE", help="write a plot of the profile and its marks")
    return p


def _number(text: str, flag: str, expected: str) -> float:
    try:
        value = float(text)
    except ValueError:
        try:
            value = float(Fraction(text.strip()))
        except (ValueError, ZeroDivisionError):
            raise InputError(f"{flag}: got {text!r}; expected {expected}") from None
    if not math.isfinite(value):
        raise InputError(f"{flag}: got {text!r}; expected {expected}")
    return value


def _whole(text: str, flag: str, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"{flag}: got {text!r}; expected {expected}") from None
    if value < 1:
        raise InputError(f"{flag}: got {value}; expected {expected}")
    return value


def _read_inputs(args):
    knives = _whole(args.knives, "--knives", "a whole number of knives N >= 1")
    if knives > MAX_KNIVES:
        raise InputError(f"--knives: got {knives}; expected at most {MAX_KNIVES} knives (as the controller)")
    parts = [part.strip() for part in args.radii_mm.split(",")]
    if len(parts) not in (1, knives):
        raise InputError(f"--radii-mm: got {len(parts)} radii for --knives {knives}; "
                         f"expected 1 radius or {knives} comma-separated radii in mm")
    radii = [_number(part, f"--radii-mm (radius {i + 1})", "a positive radius in mm")
             for i, part in enumerate(parts)]
    if len(radii) == 1:
        radii *= knives
    params = CuttingParams(
        radii_mm=tuple(radii),
        feed_mm_s=_number(args.feed_mm_s, "--feed-mm-s", "a positive feed speed in mm/s"),
        rpm=_number(args.rpm, "--rpm", "a positive spindle speed in rpm"),
        vib_um=_number(args.vib_um, "--vib-um", "a vibration amplitude >= 0 in um"),
        vib_per_rev=_number(args.vib_per_rev, "--vib-per-rev",
                            "a positive number of oscillations per revolution"),
        psi_rad=_number(args.psi_rad, "--psi-rad", "an angle in rad"),
        depth_of_cut_um=(None if args.depth_of_cut_um is None else
                         _number(args.depth_of_cut_um, "--depth-of-cut-um",
                                 "a positive depth of cut in um")),
    )
    revs = None
    if args.revs is not None:
        revs = _whole(args.revs, "--revs", "a whole number of revolutions >= 1")
    tolerance = _number(args.profile_tolerance_um, "--profile-tolerance-um",
                        "a positive tolerance in um")
    return params, revs, tolerance


def _where(error: CuttingParamsError) -> str:
    name = error.field
    if name.startswith("radii_mm["):
        return f"--radii-mm (radius {int(name[9:-1]) + 1})"
    return _FLAGS.get(name, name)


def _report(surface) -> dict:
    return {
        "model": surface.model,
        "revs": surface.revs,
        "pitch_mm": surface.pitch_mm,
        "ideal_height_um": surface.ideal_height_um,
        "marks": [{"knife": int(m.knife) + 1, "rev": int(m.revolution) + 1, "x_mm": float(m.x_mm),
                   "width_mm": float(m.width_mm), "height_um": float(m.height_um)} for m in surface.marks],
        "visible_knives": [k + 1 for k in surface.visible_knives],
    }


def _print_table(surface, params, out) -> None:
    print(f"{surface.model.upper()}: {params.knives} knife(s), {surface.revs} revolution(s); "
          f"pitch {surface.pitch_mm:.4f} mm, ideal height (eq. 3.2) "
          f"{surface.ideal_height_um:.3f} um", file=out)
    marks = surface.marks
    if not marks:
        print("no complete cuttermark: simulate more revolutions (--revs)", file=out)
        return
    print("visible knives: " + " ".join(str(k + 1) for k in surface.visible_knives), file=out)
    print(f"{'knife':>5} {'rev':>4} {'x_mm':>10} {'width_mm':>9} {'height_um':>10}", file=out)
    for m in marks:
        print(f"{m.knife + 1:>5} {m.revolution + 1:>4} {m.x_mm:>10.4f} {m.width_mm:>9.4f} {m.height_um:>10.3f}",
              file=out)
    print("per knife, mean over its complete marks:", file=out)
    print(f"{'knife':>5} {'marks':>5} {'width_mm':>9} {'height_um':>10}", file=out)
    for knife in surface.visible_knives:
        own = [m for m in marks if m.knife == knife]
        width = sum(m.width_mm for m in own) / len(own)
        height = sum(m.height_um for m in own) / len(own)
        print(f"{knife + 1:>5} {len(own):>5} {width:>9.4f} {height:>10.3f}", file=out)


def _write_csv(surface, path: str) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["x_mm", "height_um"])
        writer.writerows((f"{x:.6f}", f"{h:.6f}") for x, h in zip(surface.x_mm, surface.height_um))


def _write_png(surface, params, path: str) -> None:
    import matplotlib.pyplot as plt

    fig = profile_figure(surface, params)
    fig.savefig(path)
    plt.close(fig)


def profile_figure(surface, params):
    """Matplotlib figure of the profile, each mark coloured and labelled by its knife."""
    import matplotlib  # lazily: only --png needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11.5, 4), dpi=120)
    colours = plt.get_cmap("tab10")
    x, h = surface.x_mm, surface.height_um
    ax.plot(x, h, color="0.6", lw=0.8, label="surface profile")
    labelled = set()
    for mark in surface.marks:
        inside = (x >= mark.left_mm) & (x <= mark.right_mm)
        label = None if mark.knife in labelled else (
            f"knife {mark.knife + 1}" + ("" if mark.knife in surface.visible_knives else " (slivers only)"))
        labelled.add(mark.knife)
        ax.plot(x[inside], h[inside], color=colours(int(mark.knife) % 10), lw=1.8, label=label)
        ax.annotate(f"K{mark.knife + 1}", (mark.x_mm, mark.bottom_um), textcoords="offset points",
                    xytext=(0, -12), ha="center", fontsize=7)
    if surface.marks:
        cusp_x = [surface.marks[0].left_mm] + [m.right_mm for m in surface.marks]
        cusp_h = [surface.marks[0].left_um] + [m.right_um for m in surface.marks]
        ax.plot(cusp_x, cusp_h, "v", color="k", ms=4, label="mark bounds (cusps)")
    ax.set_xlabel("position along the workpiece x [mm]")
    ax.set_ylabel("height above the deepest point [\u00b5m]")
    vibration = (f"vibration {params.vib_um:g} \u00b5m x {params.vib_per_rev:g}/rev" if params.vib_um
                 else "no vibration")
    ax.set_title(f"{surface.model.upper()}: {params.knives} knives, {params.rpm:g} rpm, "
                 f"{params.feed_mm_s:g} mm/s, pitch {surface.pitch_mm:.3f} mm, {vibration}")
    ax.margins(y=0.15)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: (not labels[i].startswith("knife"), labels[i]))
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="upper left",
              bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7)   # beside the axes, off the profile
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    try:
        args = _parser().parse_args(argv)
        bad_png = png_path_problem("--png", args.png) if args.png else None
        if bad_png:
            raise InputError(bad_png)
        bad_csv = output_path_problem("--csv", args.csv, "a CSV file name") if args.csv else None
        if bad_csv:
            raise InputError(bad_csv)
        params, revs, tolerance = _read_inputs(args)
        surface = simulate_surface(params, model=args.model, revs=revs,
                                   profile_tolerance_um=tolerance)
    except InputError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except CuttingParamsError as error:
        print(f"{PROG}: error: {_where(error)}: {error.problem}; expected {error.expected}",
              file=sys.stderr)
        return 2
    try:
        if args.csv:
            _write_csv(surface, args.csv)
        if args.png:
            try:
                _write_png(surface, params, args.png)
            except ImportError:
                print(f"{PROG}: error: --png needs matplotlib, which is not installed; "
                      "expected it installed (pip install matplotlib)", file=sys.stderr)
                return 1
    except OSError as error:
        print(f"{PROG}: error: cannot write output file {error.filename!r}: {error.strerror}; "
              "expected a writable path", file=sys.stderr)
        return 2
    try:
        if args.json:
            print(json.dumps(_report(surface)))
        else:
            _print_table(surface, params, sys.stdout)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        sys.stdout = open(os.devnull, "w")
    return 0


if __name__ == "__main__":
    sys.exit(main())
