"""Surface-quality figures shared by the plant's ground truth and the camera pipeline.

Eq. 8.2 (cuttermark width spread) and R_max (section 8.4) in one place, so a ground-truth
figure and a measured one are computed the same way.  Pure numpy.
"""
import numpy as np

__all__ = ["width_sd_mm", "rmax"]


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
