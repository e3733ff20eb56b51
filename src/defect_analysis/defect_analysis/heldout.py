"""Held-out evaluation of the packaged diagnosis: a confusion matrix per knife count.

Records come from seeds other than the model's (seed 1), 2-8 knives, an equal number per
(knife count, class).  Every 0.01 mm sample gets Gaussian roughness of 10 % of the ideal mark
height (as in Figure 5.23); ``diagnose`` applies the 0.1 mm Gaussian filter itself.  Truth is what
the marks can show (``training.observable_class``: the simulated vibration folded by sampling at N
lowest points per revolution, its amplitude fitted through the simulator's exact lowest points),
so twice per revolution on three knives is scored as once per revolution.  Records whose visible
amplitude is between 0.25 and 1 um are neither clearly present nor absent: counted, not scored.

Confidence: the reliability table (of the diagnoses given confidence 0.8-0.9, the fraction right)
is printed with the confusion matrices.  The calibration (``calibration.py``) is fitted on another
seed of the same generator (``CALIBRATION_SEED``), so the held-out table is out of sample.

Commands: ``python -m defect_analysis.heldout [--seed S] [--per-cell N] [--json]``;
``python -m defect_analysis.heldout --fit-calibration [--out PATH]`` refits ``models/confidence_v1.json``.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field

import numpy as np

from planer_tools.cli import OneLineArgumentParser, fail

from . import calibration as C
from . import diagnosis as D
from .decision import Diagnosis
from . import training as T

__all__ = ["CLASSES", "CALIBRATION_SEED", "HeldOutResult", "heldout_records", "evaluate", "fit_calibration",
           "main"]

CLASSES = ("none", "once_per_rev", "twice_per_rev", "once_per_two_revs")
HELDOUT_SEED = 20240
CALIBRATION_SEED = 20241
KNIVES = tuple(range(2, 9))
NOISE_FRACTION = 0.10
BORDERLINE_UM = (0.25, 1.0)
RATE_TOLERANCE = 0.25      # per-rev "correct": within 25 % (the classes are 0.5, 1, 2 apart by 2x)
AMPLITUDE_TOLERANCE = 0.20


@dataclass
class Row:
    record: T.Record
    truth: str
    true_per_rev: float
    true_amplitude_um: float
    diagnosis: Diagnosis

    @property
    def correct(self) -> bool:
        return self.truth == self.diagnosis.vibration_class

    @property
    def scored(self) -> bool:
        return not (BORDERLINE_UM[0] <= self.true_amplitude_um < BORDERLINE_UM[1])


@dataclass
class HeldOutResult:
    rows: list[Row] = field(default_factory=list)

    def scored(self) -> list[Row]:
        return [r for r in self.rows if r.scored]

    def confusion(self, knives: int) -> np.ndarray:
        """Rows: truth, columns: diagnosed, both in CLASSES order."""
        m = np.zeros((len(CLASSES), len(CLASSES)), int)
        for r in self.scored():
            if r.record.knives == knives:
                m[CLASSES.index(r.truth), CLASSES.index(r.diagnosis.vibration_class)] += 1
        return m

    def knife_counts(self) -> list[int]:
        return sorted({r.record.knives for r in self.rows})

    def accuracy(self, knives: int | None = None) -> float:
        rows = [r for r in self.scored() if knives is None or r.record.knives == knives]
        return sum(r.truth == r.diagnosis.vibration_class for r in rows) / len(rows)

    def vibration_rows(self) -> list[Row]:
        return [r for r in self.scored() if r.truth != "none"]

    def per_rev_correct(self) -> float:
        return float(np.mean([math.isfinite(r.diagnosis.per_rev)
                              and abs(r.diagnosis.per_rev - r.true_per_rev) <= RATE_TOLERANCE * r.true_per_rev
                              for r in self.vibration_rows()]))

    def amplitude_within(self) -> float:
        return float(np.mean([abs(r.diagnosis.amplitude_um - r.true_amplitude_um)
                              <= AMPLITUDE_TOLERANCE * r.true_amplitude_um for r in self.vibration_rows()]))

    def reliability(self, raw: bool = False) -> list[dict]:
        """Reliability table of the scored rows' (calibrated, or raw) confidence."""
        rows = self.scored()
        conf = [r.diagnosis.raw_confidence if raw else r.diagnosis.confidence for r in rows]
        return C.reliability_table(conf, [r.correct for r in rows])

    def summary(self) -> dict:
        return {
            "reliability": self.reliability(), "reliability_raw": self.reliability(raw=True),
            "records": len(self.rows), "scored": len(self.scored()),
            "borderline_not_scored": len(self.rows) - len(self.scored()),
            "classes": list(CLASSES), "accuracy": round(self.accuracy(), 4),
            "per_knife": {str(n): {"accuracy": round(self.accuracy(n), 4),
                                   "confusion_truth_by_diagnosed": self.confusion(n).tolist()}
                          for n in self.knife_counts()},
            "per_rev_correct": round(self.per_rev_correct(), 4),
            "amplitude_within_20_pct": round(self.amplitude_within(), 4),
            "vibration_records": len(self.vibration_rows()),
        }

    def table(self) -> str:
        lines = [f"held-out: {len(self.scored())} scored, {len(self.rows) - len(self.scored())} borderline "
                 f"(0.25-1 um visible) not scored; rows = truth, columns = diagnosed {CLASSES}"]
        for n in self.knife_counts():
            m = self.confusion(n)
            lines.append(f"{n} knives: {int(np.trace(m))}/{int(m.sum())}")
            lines.extend("   " + " ".join(f"{v:3d}" for v in row) for row in m)
        lines.append(f"class accuracy {self.accuracy():.3f}; per-rev correct {self.per_rev_correct():.3f}, "
                     f"amplitude within 20 % {self.amplitude_within():.3f} of {len(self.vibration_rows())} "
                     "vibration records")
        lines.append("confidence reliability (scored records): bin, count, fraction right, mean confidence "
                     "-- calibrated | raw")
        raw = {tuple(r["bin"]): r for r in self.reliability(raw=True)}
        cal = {tuple(r["bin"]): r for r in self.reliability()}
        for b in sorted(set(raw) | set(cal)):
            cells = []
            for table in (cal, raw):
                r = table.get(b)
                cells.append(f"{r['count']:4d} {r['right_fraction']:6.3f} {r['mean_confidence']:6.3f}" if r
                             else f"{'-':>4} {'':6} {'':6}")
            lines.append(f"  {b[0]:.1f}-{b[1]:.1f}: " + " | ".join(cells))
        return "\n".join(lines)


def heldout_records(seed: int = HELDOUT_SEED, knives=KNIVES, per_cell: int = 8,
                    noise_fraction: float = NOISE_FRACTION) -> list[T.Record]:
    if seed == T.DEFAULT_SEED:
        raise ValueError(f"seed {seed} is the packaged model's training seed; a held-out set needs another")
    rng = np.random.default_rng(seed)
    out = []
    for n in knives:
        for c in CLASSES:
            for _ in range(per_cell):
                rec = T.draw_record(rng, n, c)
                ideal_um = (rec.feed_mm_s * 60 / (n * rec.rpm)) ** 2 / (8 * rec.radius_mm) * 1e3  # eq. 3.2
                out.append(T.Record(**{**rec.__dict__, "noise_um": noise_fraction * ideal_um}))
    return out


def evaluate(records, model=None, progress=None, calibration="packaged") -> HeldOutResult:
    """Diagnose every record (``calibration``: as ``diagnosis.diagnose``, None = raw confidence)."""
    model = model or D.load_model()
    result = HeldOutResult()
    for i, rec in enumerate(records):
        surface = T.simulate_record(rec)
        truth, rate, amp = T.observable_class(rec, surface)
        x, z = T.record_profile(rec, surface=surface)
        d = D.diagnose(x, z, rec.knives, rec.rpm, rec.feed_mm_s, rec.radius_mm, model=model,
                       calibration=calibration)
        result.rows.append(Row(rec, truth, rate, amp, d))
        if progress and (i + 1) % 32 == 0:
            progress(f"held-out {i + 1}/{len(records)}")
    return result


def fit_calibration(seed: int = CALIBRATION_SEED, per_cell: int = 8, progress=None) -> C.Calibration:
    """Isotonic calibration of the raw confidence on the scored records of ``seed``.

    Parameters
    ----------
    seed : int
        Generator seed (not the model's, nor the held-out one, to keep the table out of sample).
    per_cell : int
        Records per (knife count, class).
    progress : callable, optional

    Returns
    -------
    Calibration
    """
    result = evaluate(heldout_records(seed, per_cell=per_cell), progress=progress, calibration=None)
    rows = result.scored()
    return C.fit_isotonic([r.diagnosis.raw_confidence for r in rows], [r.correct for r in rows],
                          {"seed": seed, "per_cell": per_cell, "knives": list(KNIVES), "scored": len(rows),
                           "noise_fraction": NOISE_FRACTION, "command": "python -m defect_analysis.heldout "
                           f"--fit-calibration --seed {seed} --per-cell {per_cell}"})


def main(argv=None) -> int:
    p = OneLineArgumentParser(prog="python -m defect_analysis.heldout", description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=HELDOUT_SEED,
                   help=f"generator seed of the held-out set (default {HELDOUT_SEED}; not the model's seed 1)")
    p.add_argument("--per-cell", type=int, default=8, help="records per (knife count, class)")
    p.add_argument("--json", action="store_true", help="print the summary (confusion matrices) as JSON")
    p.add_argument("--fit-calibration", action="store_true",
                   help=f"fit the confidence calibration (default seed {CALIBRATION_SEED}) and write --out")
    p.add_argument("--out", default=str(C.DEFAULT_CALIBRATION_PATH), help="calibration file to write")
    args = p.parse_args(argv)
    if args.fit_calibration and args.seed == HELDOUT_SEED:
        args.seed = CALIBRATION_SEED
    if not 1 <= args.per_cell <= 1000:
        return fail(p.prog, f"--per-cell {args.per_cell}: expected 1..1000 records per knife count and class")
    if args.seed < 0:
        return fail(p.prog, f"--seed {args.seed}: expected an integer >= 0")
    if args.fit_calibration:
        try:
            cal = fit_calibration(args.seed, args.per_cell, progress=lambda s: print(s, file=sys.stderr, flush=True))
            cal.save(args.out)
        except (ValueError, OSError) as err:
            return fail(p.prog, str(err))
        print(f"wrote {args.out}: raw blocks {list(zip(cal.raw_lo, cal.raw_hi))} -> calibrated {list(cal.calibrated)}")
        return 0
    try:
        records = heldout_records(args.seed, per_cell=args.per_cell)
    except ValueError as err:
        return fail(p.prog, str(err))
    result = evaluate(records, progress=lambda s: print(s, file=sys.stderr, flush=True))
    print(json.dumps(result.summary(), indent=1) if args.json else result.table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
