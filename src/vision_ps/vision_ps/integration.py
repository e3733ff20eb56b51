"""Height from surface gradients: Frankot-Chellappa global integration (thesis section 4.2.4).

Frankot and Chellappa (1988) project the gradient field onto integrable surfaces in the Fourier
domain: Z(w) = -j (w_x P + w_y Q) / (w_x^2 + w_y^2).  For the 1-D profile of a planed surface
(q = 0, section 4.2.2) this is Z = P / (j w_x): FFT integration of p(x).  The FFT assumes the
gradient is periodic; ``extension="odd"`` (default) integrates the odd extension [p, -p reversed]
instead, which is periodic and continuous, so the profile has no wrap-around error and keeps its
tilt; ``extension=None`` is the plain transform (the mean gradient is then lost).
Pure numpy, no ROS.
"""
from __future__ import annotations

import numpy as np

__all__ = ["frankot_chellappa_1d", "frankot_chellappa", "detrend"]


def frankot_chellappa_1d(p, dx: float, extension: str | None = "odd") -> np.ndarray:
    """Integrate the gradient p (dz/dx) sampled every ``dx``; result in the units of p * dx,
    zero mean.  Section 4.2.4 (Frankot-Chellappa in 1-D: Z = P / (j w))."""
    p = np.asarray(p, np.float64)
    n = p.size
    if n < 2:
        return np.zeros(n)
    if extension == "odd":
        src = np.concatenate((p, -p[::-1]))
    elif extension is None:
        src = p - p.mean()
    else:
        raise ValueError(f"extension: got {extension!r}; expected 'odd' or None")
    m = src.size
    w = 2.0 * np.pi * np.fft.rfftfreq(m, d=dx)
    spec = np.fft.rfft(src)
    out = np.zeros_like(spec)
    out[1:] = spec[1:] / (1j * w[1:])  # Z = P / (j w), DC (the unknown constant) set to 0
    z = np.fft.irfft(out, n=m)[:n]
    return z - z.mean()


def frankot_chellappa(p, q, dx: float = 1.0, dy: float = 1.0) -> np.ndarray:
    """Classic 2-D Frankot-Chellappa: Z = -j (w_x P + w_y Q) / (w_x^2 + w_y^2)."""
    p = np.asarray(p, np.float64)
    q = np.asarray(q, np.float64)
    rows, cols = p.shape
    wx = 2.0 * np.pi * np.fft.fftfreq(cols, d=dx)[None, :]
    wy = 2.0 * np.pi * np.fft.fftfreq(rows, d=dy)[:, None]
    den = wx ** 2 + wy ** 2
    den[0, 0] = 1.0
    z = (-1j * wx * np.fft.fft2(p) - 1j * wy * np.fft.fft2(q)) / den
    z[0, 0] = 0.0
    return np.real(np.fft.ifft2(z))


def detrend(z, order: int = 1) -> np.ndarray:
    """Remove the least-squares polynomial of ``order`` (form removal; 0 = mean only)."""
    z = np.asarray(z, np.float64)
    if z.size <= order + 1 or order < 0:
        return z - (z.mean() if z.size else 0.0)
    t = np.linspace(-1.0, 1.0, z.size)
    coef = np.polynomial.polynomial.polyfit(t, z, order)
    return z - np.polynomial.polynomial.polyval(t, coef)
