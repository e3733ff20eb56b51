"""``planer-diagnose``: vibration-defect diagnosis of a measured profile CSV.

    planer-diagnose PROFILE.csv --knives N --rpm W --feed-mm-s V [--radius-mm R] [--json] [--png FILE]

The CSV has a header ``x_mm,height_um`` and one sample per line.  Bad input (unreadable or
malformed CSV, a profile shorter than two revolutions, inconsistent parameters) prints one
line on stderr -- what, where, what was expected -- and exits 2.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys

import numpy as np

from planer_tools.cli import png_path_problem, quiet_on_closed_pipe

from .competitive import ModelFileError
from .decision import Diagnosis
from .diagnosis import diagnose
from .profile_analysis import DiagnosisInputError

EXIT_USAGE = 2
COLUMNS = ("x_mm", "height_um")


class _InputError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        raise _InputError(f"{message} (see planer-diagnose --help)")   # main() adds the prefix


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="planer-diagnose", description="Diagnose cutterhead vibration from a surface profile.")
    ap.add_argument("profile", metavar="PROFILE.csv", help="CSV with header x_mm,height_um")
    ap.add_argument("--knives", type=int, required=True, help="number of knives N")
    ap.add_argument("--rpm", type=float, required=True, help="spindle speed [rev/min]")
    ap.add_argument("--feed-mm-s", type=float, required=True, help="feed speed [mm/s]")
    ap.add_argument("--radius-mm", type=float, help="cutter radius [mm] (enables run-out from widths)")
    ap.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    ap.add_argument("--png", metavar="FILE", help="plot profile, IMFs and envelopes to FILE")
    return ap


def read_profile(path: str):
    """x_mm, height_um from the CSV; _InputError naming the line for anything malformed."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:   # -sig: spreadsheets write a BOM
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise _InputError(f"{path}: cannot read ({reason}); expected a readable CSV file") from None
    if not rows:
        raise _InputError(f"{path}: empty file; expected a header x_mm,height_um and samples")
    header = [c.strip() for c in rows[0]]
    if tuple(header) != COLUMNS:
        raise _InputError(f"{path}:1: header {','.join(header)!r}; expected 'x_mm,height_um'")
    xs, zs = [], []
    for line, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise _InputError(f"{path}:{line}: {len(row)} fields; expected 2 (x_mm,height_um)")
        try:
            x, z = float(row[0]), float(row[1])
        except ValueError:
            raise _InputError(f"{path}:{line}: {','.join(row)!r} is not numeric; expected two numbers") from None
        if not (math.isfinite(x) and math.isfinite(z)):
            raise _InputError(f"{path}:{line}: {','.join(row)!r} is not finite; expected finite numbers")
        xs.append(x)
        zs.append(z)
    if len(xs) < 2:
        raise _InputError(f"{path}: {len(xs)} sample(s); expected a profile of at least two revolutions")
    x = np.asarray(xs)
    bad = np.flatnonzero(np.diff(x) <= 0)
    if bad.size:
        line = int(bad[0]) + 3  # header is line 1, sample i is line i + 2 (no blank lines)
        raise _InputError(f"{path}:{line}: x_mm {x[bad[0] + 1]:g} not after {x[bad[0]]:g}; "
                          "expected strictly increasing x_mm")
    return x, np.asarray(zs)


def _text(d: Diagnosis) -> str:
    lines = [f"vibration: {d.vibration_class}"]
    if d.vibration_class != "none":
        lines.append(f"  {d.per_rev:.2f} oscillations per revolution (EMD, eq. 5.8), "
                     f"amplitude {d.amplitude_um:.2f} um")
    lines.append(f"confidence: {d.confidence:.2f} (network vote: {d.network_class})")
    lines.append("run-out from minima [um]: " + ", ".join("-" if v is None else f"{v:.2f}" for v in d.runouts_um))
    if d.runouts_from_widths_um is not None:
        lines.append("run-out from widths [um]: " + ", ".join(f"{v:.2f}" for v in d.runouts_from_widths_um))
    lines.append("PCA (3x3, |coefficients|, columns = components):")
    lines.extend("  " + " ".join(f"{v:7.4f}" for v in row) for row in d.pca)
    lines.extend(f"note: {n}" for n in d.notes)
    return "\n".join(lines)


def write_png(d: Diagnosis, path: str) -> None:
    """Profile, IMFs and envelopes, labelled with units (matplotlib imported only here)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = d.analysis
    n_imf = min(a.imfs.shape[0], 3)
    residue_um = a.height_um - a.imfs.sum(axis=0)   # what the sifting left: the slowest trend
    fig, axes = plt.subplots(3 + n_imf, 1, figsize=(12, 2.3 * (3 + n_imf)), sharex=True)

    def legend(ax):  # beside the axes, never over the curves
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)

    ax = axes[0]
    ax.plot(a.x_mm, a.height_um, color="C0", lw=2.5, alpha=0.45, label="Gaussian-filtered (0.1 mm)")
    ax.plot(a.x_mm, a.raw_height_um, color="k", lw=0.6, label="measured")
    ax.set_title("profile: measured and filtered (section 5.5)", fontsize=10)
    legend(ax)
    ax = axes[1]
    mean = a.height_um.mean()
    ax.plot(a.x_mm, a.height_um - mean, color="C0", lw=0.8, label="filtered profile\n(mean removed)")
    if a.envelopes is not None:
        e = a.envelopes
        ax.plot(e.x_mm, e.upper_um, "C3--", lw=1, label="upper envelope")
        ax.plot(e.x_mm, e.lower_um, "C2--", lw=1, label="lower envelope")
        ax.plot(e.x_mm, e.mean_um, "k:", lw=1, label="mean envelope")
        ax.set_title("envelopes through the cusps and mark bottoms (PCA input, section 5.4)", fontsize=10)
    else:
        ax.set_title("envelopes: too few extrema for envelopes (no PCA)", fontsize=10)
    legend(ax)
    for i in range(n_imf):
        ax = axes[2 + i]
        rate = a.imf_rates[i][0]
        role = ("vibration" if i + 1 == a.vibration_imf
                else "cuttermark waviness" if i == 0 else "slower component")
        ax.plot(a.x_mm, a.imfs[i], color=f"C{4 + i}", lw=0.9, label=f"IMF {i + 1}")
        ax.set_title(f"IMF {i + 1} ({role}): "
                     + (f"{rate:.2f} oscillations per revolution (eq. 5.8)" if math.isfinite(rate)
                        else "no whole oscillation"), fontsize=10)
        legend(ax)
    ax = axes[-1]
    ax.plot(a.x_mm, residue_um, color="0.3", lw=0.9, label="residue")
    ax.set_title(f"residue: filtered profile minus the {a.imfs.shape[0]} IMF(s)", fontsize=10)
    half_um = max(0.6 * float(np.ptp(residue_um)), 0.5)   # a flat residue gets a readable 1 um span
    ax.set_ylim(float(np.mean(residue_um)) - half_um, float(np.mean(residue_um)) + half_um)
    ax.ticklabel_format(axis="y", useOffset=False)
    legend(ax)
    for ax in axes:
        ax.set_ylabel("height [um]")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"planer-diagnose: {d.vibration_class}, {d.amplitude_um:.2f} um"
                 + ("" if d.vibration_class == "none" else f", {d.per_rev:.2f} per revolution")
                 + f" ({a.knives} knives, {a.rpm:g} rpm, {a.feed_mm_s:g} mm/s)")
    axes[-1].set_xlabel("x along the workpiece [mm]")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    finally:
        plt.close(fig)


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    try:
        args = _parser().parse_args(argv)
        bad_png = png_path_problem("--png", args.png) if args.png else None
        if bad_png:
            raise _InputError(bad_png)
        x, z = read_profile(args.profile)
        d = diagnose(x, z, args.knives, args.rpm, args.feed_mm_s, args.radius_mm)
        if args.png:
            try:
                write_png(d, args.png)
            except OSError as exc:
                raise _InputError(f"--png {args.png}: cannot write ({exc.strerror or exc}); "
                                  "expected a writable path") from None
    except _InputError as exc:
        print(f"planer-diagnose: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except DiagnosisInputError as exc:
        print(f"planer-diagnose: {args.profile}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (ModelFileError, FileNotFoundError) as exc:
        print(f"planer-diagnose: model: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if args.json:
        print(json.dumps(d.to_json_dict(), allow_nan=False))
    else:
        print(_text(d))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
