"""Confidence calibration: the vote agreement mapped to the fraction of diagnoses that are right.

The raw confidence (``decision.decide``: 0.9 + up to 0.1 network margin when the network, the EMD
rate and the minima fit agree, 0.7 for two of three, 0.45 otherwise, 0.9 / 0.6 for "none") is a
ranking, not a probability.  Isotonic regression (pool-adjacent-violators) of "class right" on the
raw score over held-out records gives a non-decreasing step map: every raw score within a pooled
block [lowest, highest raw score in it] gets the block's rate, shrunk as (right + 1) / (count + 2)
(Laplace) so that a block of all-right records does not claim 1; between blocks it is interpolated
linearly, beyond them held.  The fit is stored with the packaged model
(``models/confidence_v1.json``) and made by ``python -m defect_analysis.heldout --fit-calibration``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_CALIBRATION_PATH", "Calibration", "fit_isotonic", "load_packaged", "reliability_table"]

DEFAULT_CALIBRATION_PATH = Path(__file__).resolve().parent / "models" / "confidence_v1.json"
RELIABILITY_BINS = tuple(np.round(np.arange(0.0, 1.01, 0.1), 2))


@dataclass(frozen=True)
class Calibration:
    raw_lo: tuple  # each block's lowest raw score (ascending)
    raw_hi: tuple  # its highest
    calibrated: tuple  # its calibrated confidence (non-decreasing)
    metadata: dict

    def apply(self, raw_confidence: float) -> float:
        """Calibrated confidence of one raw score (NaN stays NaN)."""
        if not math.isfinite(raw_confidence):
            return raw_confidence
        knots = [v for lo, hi in zip(self.raw_lo, self.raw_hi) for v in (lo, hi)]
        values = [c for c in self.calibrated for _ in (0, 1)]
        return float(np.interp(raw_confidence, knots, values))

    def to_json_dict(self) -> dict:
        return {"method": "isotonic (pool-adjacent-violators), Laplace-shrunk blocks", "raw_lo": list(self.raw_lo),
                "raw_hi": list(self.raw_hi), "calibrated": list(self.calibrated), "metadata": self.metadata}

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_json_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "Calibration":
        doc = json.loads(Path(path).read_text())
        try:
            lo, hi, cal = (tuple(float(v) for v in doc[k]) for k in ("raw_lo", "raw_hi", "calibrated"))
        except KeyError as exc:
            raise ValueError(f"{path}: no {exc} (python -m defect_analysis.heldout --fit-calibration writes it)") \
                from None
        knots = [v for a, b in zip(lo, hi) for v in (a, b)]
        if not lo or not len(lo) == len(hi) == len(cal) or any(b < a for a, b in zip(knots, knots[1:])):
            raise ValueError(f"{path}: raw_lo, raw_hi and calibrated must be equally long, the blocks ascending")
        return cls(lo, hi, cal, dict(doc.get("metadata", {})))


def fit_isotonic(raw_confidence, correct, metadata=None) -> Calibration:
    """Isotonic fit of ``correct`` (bool) on ``raw_confidence`` (module docstring).

    Parameters
    ----------
    raw_confidence : sequence of float
        Raw scores of held-out diagnoses.
    correct : sequence of bool
        Whether each diagnosis' class was right.
    metadata : dict, optional
        Stored with the fit (seed, records).

    Returns
    -------
    Calibration
    """
    raw = np.asarray(raw_confidence, float)
    ok = np.asarray(correct, bool)
    if raw.size == 0 or raw.size != ok.size:
        raise ValueError("fit_isotonic: expected one correctness per raw score, at least one")
    order = np.argsort(raw, kind="stable")
    levels = np.unique(raw[order])
    merged = []  # [lowest score, highest score, right, count]
    for v in levels:
        merged.append([float(v), float(v), int(ok[raw == v].sum()), int((raw == v).sum())])
        while len(merged) > 1 and merged[-2][2] / merged[-2][3] >= merged[-1][2] / merged[-1][3]:
            _, hi, r2, c2 = merged.pop()
            merged[-1] = [merged[-1][0], hi, merged[-1][2] + r2, merged[-1][3] + c2]
    return Calibration(tuple(b[0] for b in merged), tuple(b[1] for b in merged),
                       tuple(round((r + 1) / (c + 2), 4) for _, _, r, c in merged),
                       dict(metadata or {}, blocks=[{"raw": [lo, hi], "right": r, "count": c}
                                                    for lo, hi, r, c in merged]))


@lru_cache(maxsize=2)
def _cached(path: str, mtime: float) -> Calibration:
    return Calibration.load(path)


def load_packaged(path=None) -> Calibration | None:
    """The packaged calibration, or None when there is none (the raw score is then the confidence)."""
    path = Path(path) if path is not None else DEFAULT_CALIBRATION_PATH
    try:
        return _cached(str(path), path.stat().st_mtime)
    except OSError:
        return None


def reliability_table(confidence, correct, bins=RELIABILITY_BINS) -> list[dict]:
    """Per confidence bin [lo, hi): count, fraction right, mean confidence (empty bins left out).

    Parameters
    ----------
    confidence : sequence of float
    correct : sequence of bool
    bins : sequence of float
        Bin edges; the last bin includes its upper edge.

    Returns
    -------
    list of dict
        ``{"bin": [lo, hi], "count", "right_fraction", "mean_confidence"}``.
    """
    c = np.asarray(confidence, float)
    ok = np.asarray(correct, bool)
    rows = []
    for i, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
        sel = (c >= lo) & ((c < hi) | ((i == len(bins) - 2) & (c <= hi)))
        if sel.any():
            rows.append({"bin": [float(lo), float(hi)], "count": int(sel.sum()),
                         "right_fraction": round(float(ok[sel].mean()), 4),
                         "mean_confidence": round(float(c[sel].mean()), 4)})
    return rows
