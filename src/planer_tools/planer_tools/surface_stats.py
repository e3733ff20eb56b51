"""Surface-quality figures shared by the plant's ground truth, the camera pipeline and the diagnosis.

Eq. 8.2 (cuttermark width spread), R_max (section 8.4) and what counts as a knife's mark, in one place so
that a ground-truth figure and a measured one are computed the same way.  Pure numpy.
"""
import numpy as np

__all__ = ["width_sd_mm", "rmax", "MIN_MARK_DEPTH_UM", "has_own_trough", "knives_leaving_marks"]

# A trough shallower than this below its lower cusp is no mark of its own: the camera's mark depths scatter
# by about 0.1 um around the ground truth (735 g mm imbalance at 3000 rpm, 0.12 um and 0.5 um troughs).
MIN_MARK_DEPTH_UM = 0.25


def has_own_trough(left_um, right_um, bottom_um, min_depth_um: float = MIN_MARK_DEPTH_UM) -> np.ndarray:
    """Per mark: its lowest point lies at least ``min_depth_um`` (and > 0) below both bounding cusps.

    The one definition of a knife "leaving a mark", shared by the surface simulator, the plant's
    ground truth, the camera and the diagnosis: a pass whose stretch of surface is a sliver on a
    neighbour's flank (its lowest point is a cusp) or a shallower trough is part of the surface,
    but no cuttermark one can see or measure (section 5.3).  NaN heights give False.
    """
    depth = np.minimum(np.asarray(left_um, float), np.asarray(right_um, float)) - np.asarray(bottom_um, float)
    with np.errstate(invalid="ignore"):
        return (depth >= min_depth_um) & (depth > 0)


def knives_leaving_marks(knife, left_um, right_um, bottom_um,
                         min_depth_um: float = MIN_MARK_DEPTH_UM) -> tuple[int, ...]:
    """Sorted knives (as numbered in ``knife``) with at least one mark of their own (``has_own_trough``)."""
    own = has_own_trough(left_um, right_um, bottom_um, min_depth_um)
    return tuple(int(k) for k in np.unique(np.asarray(knife)[own]))


def width_sd_mm(widths_mm, pitch_mm: float | None = None, expected_count: int | None = None) -> float:
    """Eq. 8.2: SD = sqrt(1/N_c sum (S_i - S)^2), S the desired pitch (mean width if None).

    ``expected_count`` (e.g. knives x revolutions) counts vanished marks as width 0, as
    Table 8.8 does (S_2 = 0.00 for the knife that left no mark).
    """
    w = np.asarray(widths_mm, np.float64).ravel()
    if expected_count is not None and expected_count > w.size:
        w = np.concatenate((w, np.zeros(int(expected_count) - w.size)))
    if w.size == 0:
        return float("nan")
    ref = float(np.mean(w)) if pitch_mm is None else float(pitch_mm)
    return float(np.sqrt(np.mean((w - ref) ** 2)))


def rmax(heights) -> float:
    """R_max: largest peak-to-valley height of the evaluated profile (section 8.4)."""
    h = np.asarray(heights, np.float64)
    h = h[np.isfinite(h)]
    return float(h.max() - h.min()) if h.size else float("nan")
