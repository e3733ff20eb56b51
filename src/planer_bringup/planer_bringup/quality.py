"""The one surface-quality evaluator of the whole-machine scenarios (section 8.4), in-process and graph.

From the marks of a sample length (their widths and 0-based knives) and the profile heights there:
* eq. 8.2: SD = sqrt(1/N_c sum (S_i - S)^2), S = the desired pitch (eq. 3.1), N_c = the expected
  marks (knives x revolutions); a mark that is missing counts as S_i = 0, as Table 8.8 does;
* R_max: peak to valley of the heights;
* visible knives (1-based) and the mean mark width per knife.
The figures themselves are ``planer_tools.surface_stats`` (shared with the plant's ground-truth
quality and the camera pipeline).
"""
from __future__ import annotations

import numpy as np

from planer_tools.surface_stats import rmax, width_sd_mm

__all__ = ["surface_quality", "mean_width_per_knife"]


def mean_width_per_knife(knives, widths_mm) -> dict:
    """{"1": mean width [mm] of knife 1's marks, ...} for the knives (0-based in ``knives``) that have marks."""
    per: dict = {}
    for k, w in zip(knives, widths_mm):
        per.setdefault(int(k) + 1, []).append(float(w))
    return {str(k): float(np.mean(v)) for k, v in sorted(per.items())}


def surface_quality(widths_mm, knives, expected_marks: int, pitch_mm: float, heights_um, own=None) -> dict:
    """Eq. 8.2, R_max, visible knives and per-knife widths of one sample length.

    ``knives`` 0-based per mark; ``own`` per mark: the mark is a trough of the knife's own
    (``surface_stats.has_own_trough``); None: every mark makes its knife visible.
    """
    knives = [int(k) for k in knives]
    widths = [float(w) for w in widths_mm]
    shown = knives if own is None else [k for k, o in zip(knives, own) if o]
    return {"width_sd_mm": width_sd_mm(widths_mm, pitch_mm, expected_marks),               # eq. 8.2
            "rmax_um": rmax(heights_um),
            "visible_knives": sorted({k + 1 for k in shown}),
            "marks": len(widths), "expected_marks": int(expected_marks), "_widths_mm": widths,
            "mean_width_mm_per_knife": mean_width_per_knife(knives, widths)}
