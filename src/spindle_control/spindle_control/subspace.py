"""Black-box fitting of the sweep: N4SID subspace estimate, prediction-error refinement (eq. 6.6), fit.

* ``n4sid``: Van Overschee & De Moor (1994) - oblique projection of the future outputs on the
  past data along the future inputs, SVD, shift invariance for A and C, then B and the initial
  state by linear least squares with D = 0.  Written by hand: the pinned package set has no
  maintained Python N4SID (python-control 0.10.2 has none).
* ``refine_pem``: the N4SID model as an output-error transfer function B(q)/F(q) with its initial
  filter state, refined by ``scipy.optimize.least_squares`` on the simulated output error
  (V = mean e^2 / 2, eq. 6.6; for an output-error model the one-step predictor is the simulation).
* ``fit_pct``: the NRMSE fit of MATLAB's ``compare`` (initial state estimated),
  fit = 100 (1 - ||y - y_hat|| / ||y - mean(y)||), with drift and spindle harmonics
  (``nuisance_basis``) fitted jointly and left out of the residual.
* ``balanced_realisation``: states of comparable size, so that Q = alpha I is well conditioned.

The procedure and the choices behind it: docs/controller/identification.md.
"""
from __future__ import annotations

import numpy as np
from scipy import linalg, signal
from scipy.optimize import least_squares

from .plant_model import IdentificationError, free_response

__all__ = ["n4sid", "refine_pem", "fit_pct", "nuisance_basis", "remove_nuisance", "balanced_realisation",
           "MAX_POLE_RADIUS"]


def _hankel(x: np.ndarray, rows: int, cols: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(x, cols)[:rows].copy()


def _b_x0_lstsq(a, c, u, y):
    """B and x0 by linear least squares for known A, C and D = 0."""
    n = a.shape[0]
    cols = []
    for m in range(n):
        e = np.zeros((n, 1))
        e[m, 0] = 1.0
        num, den = signal.ss2tf(a, e, c, np.zeros((1, 1)))
        cols.append(signal.lfilter(num[0], den, u))
    phi = np.column_stack(cols + [free_response(a, c, len(u))])
    theta, *_ = np.linalg.lstsq(phi, y, rcond=None)
    return theta[:n].reshape(n, 1), theta[n:]


def n4sid(u: np.ndarray, y: np.ndarray, order: int, block_rows: int = 20):
    """Hand-written N4SID (oblique projection, unweighted SVD). Returns (A, B, C, x0, singular values)."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    i = max(block_rows, order + 2)
    j = len(u) - 2 * i + 1
    if j < 10 * i:
        raise IdentificationError(f"n4sid: {len(u)} samples are too few for {i} block rows")
    uh, yh = _hankel(u, 2 * i, j), _hankel(y, 2 * i, j)
    up, uf, yp, yf = uh[:i], uh[i:], yh[:i], yh[i:]
    wp = np.vstack([up, yp])
    # projection onto the orthogonal complement of the future inputs
    q, _ = np.linalg.qr(uf.T)
    perp = lambda m: m - (m @ q) @ q.T  # noqa: E731
    yf_p, wp_p = perp(yf), perp(wp)
    obl = (yf_p @ np.linalg.pinv(wp_p)) @ wp                  # oblique projection Yf /_Uf Wp
    us, s, _ = np.linalg.svd(obl, full_matrices=False)
    gam = us[:, :order] * np.sqrt(s[:order])                 # extended observability matrix
    c = gam[:1, :]
    a, *_ = np.linalg.lstsq(gam[:-1], gam[1:], rcond=None)   # shift invariance
    b, x0 = _b_x0_lstsq(a, c, u, y)
    return a, b, c, x0, s


def _tf_from_ss(a, b, c):
    num, den = signal.ss2tf(a, b, c, np.zeros((1, 1)))
    return num[0][1:], den[1:]  # strictly proper: leading numerator coefficient is 0


def _ss_from_tf(bnum: np.ndarray, fden: np.ndarray):
    """Observable canonical realisation of (b1 q^-1 + .. + bn q^-n) / (1 + f1 q^-1 + .. + fn q^-n)."""
    n = len(fden)
    a = np.zeros((n, n))
    a[:, 0] = -fden
    a[:-1, 1:] = np.eye(n - 1)
    return a, bnum.reshape(n, 1), np.eye(1, n)


def _oe_sim(bnum, fden, zi, u):
    y, _ = signal.lfilter(np.r_[0.0, bnum], np.r_[1.0, fden], u, zi=zi)
    return y


MAX_POLE_RADIUS = 0.99   # a time constant >= 0.1 s is drift, not the dynamics of a spindle (modes of hundreds of Hz)


def refine_pem(u, y, a, b, c, nuisance: np.ndarray | None = None, max_nfev: int = 40):
    """Prediction-error (output-error) refinement of (A, B, C) by least squares on eq. 6.6.

    ``nuisance``: optional regressor columns (sensor drift trend, spindle-synchronous vibration)
    projected out of the output error at every evaluation (variable projection).
    """
    n = a.shape[0]
    bnum, fden = _tf_from_ss(a, b, c)
    p = np.roots(np.r_[1.0, fden])
    if np.max(np.abs(p)) >= MAX_POLE_RADIUS:   # unstable or slow start: pull the poles inside
        p = np.where(np.abs(p) >= MAX_POLE_RADIUS, 0.97 * p / np.abs(p), p)
        fden = np.real(np.poly(p))[1:]
    scale = max(np.std(y), 1e-9)
    q = np.linalg.qr(nuisance)[0] if nuisance is not None else None

    def resid(theta):
        bb, ff, zi = theta[:n], theta[n:2 * n], theta[2 * n:]
        if np.max(np.abs(np.roots(np.r_[1.0, ff]))) >= MAX_POLE_RADIUS:
            return np.full(len(u), 1e3)
        e = (_oe_sim(bb, ff, zi, u) - y) / scale
        if q is not None:
            e = e - q @ (q.T @ e)
        return e

    a0, b0, c0 = _ss_from_tf(bnum, fden)
    _, x0 = _b_x0_lstsq(a0, c0, u, y)
    zi0 = _zi_from_x0(a0, c0, x0, bnum, fden, u, y)
    theta0 = np.r_[bnum, fden, zi0]
    sol = least_squares(resid, theta0, method="lm", max_nfev=max_nfev * (3 * n + 1), xtol=1e-8, ftol=1e-9)
    ok = np.max(np.abs(np.roots(np.r_[1.0, sol.x[n:2 * n]]))) < MAX_POLE_RADIUS
    theta = sol.x if ok and np.sum(resid(sol.x) ** 2) <= np.sum(resid(theta0) ** 2) else theta0
    return _ss_from_tf(theta[:n], theta[n:2 * n])


def _zi_from_x0(a, c, x0, bnum, fden, u, y):
    """lfilter initial conditions reproducing the free response C A^k x0 (least squares)."""
    n = len(fden)
    free = free_response(a, c, 4 * n + 8) @ x0
    cols = []
    for m in range(n):
        zi = np.zeros(n)
        zi[m] = 1.0
        cols.append(signal.lfilter(np.r_[0.0, bnum], np.r_[1.0, fden], np.zeros(4 * n + 8), zi=zi)[0])
    z, *_ = np.linalg.lstsq(np.column_stack(cols), free, rcond=None)
    return z


def nuisance_basis(samples: int, sample_period_s: float, spindle_hz: float | None = None,
                   trend_degree: int = 6, harmonics: int = 3) -> np.ndarray:
    """Regressors of what the input does not cause: sensor drift (Legendre trend, section 8.4) and
    the spindle-synchronous residual vibration (Table 6.2) when the spindle turns at ``spindle_hz``."""
    x = np.linspace(-1.0, 1.0, samples)
    cols = [np.polynomial.legendre.legval(x, np.eye(trend_degree + 1)[d]) for d in range(trend_degree + 1)]
    if spindle_hz is not None and spindle_hz > 0:
        t = np.arange(samples) * sample_period_s
        for h in range(1, harmonics + 1):
            if h * spindle_hz < 0.45 / sample_period_s:
                cols += [np.cos(2 * np.pi * h * spindle_hz * t), np.sin(2 * np.pi * h * spindle_hz * t)]
    return np.column_stack(cols)


def remove_nuisance(u, y, nuisance, fir_taps: int = 80):
    """Output minus its nuisance part, estimated jointly with a long FIR model of the plant."""
    fir = np.lib.stride_tricks.sliding_window_view(np.r_[np.zeros(fir_taps - 1), u], fir_taps)[:, ::-1]
    phi = np.column_stack([fir, nuisance])
    theta, *_ = np.linalg.lstsq(phi, y, rcond=None)
    return y - nuisance @ theta[fir_taps:]


def fit_pct(a, b, c, u, y, nuisance: np.ndarray | None = None) -> float:
    """NRMSE fit [%] with the initial state estimated (MATLAB ``compare`` convention).

    With ``nuisance`` (drift trend, spindle harmonics) those components are fitted jointly and
    removed from the residual (not from the denominator): they are not caused by the input.
    """
    num, den = signal.ss2tf(a, b, c, np.zeros((1, 1)))
    forced = signal.lfilter(num[0], den, u)
    free = free_response(a, c, len(u))
    extra = nuisance if nuisance is not None else np.ones((len(u), 1))
    phi = np.column_stack([free, extra])
    theta, *_ = np.linalg.lstsq(phi, y - forced, rcond=None)
    resid = y - forced - phi @ theta
    return float(100.0 * (1.0 - np.linalg.norm(resid) / max(np.linalg.norm(y - np.mean(y)), 1e-12)))


def balanced_realisation(a, b, c):
    """Balanced realisation (equal, diagonal controllability and observability Gramians)."""
    wc = linalg.solve_discrete_lyapunov(a, b @ b.T)
    wo = linalg.solve_discrete_lyapunov(a.T, c.T @ c)
    lc = linalg.cholesky(wc + 1e-18 * np.eye(len(a)), lower=True)
    u_, s, _ = np.linalg.svd(lc.T @ wo @ lc)
    t = lc @ u_ @ np.diag(s ** -0.25)
    ti = np.linalg.inv(t)
    ab, bb, cb = ti @ a @ t, ti @ b, c @ t
    # sign convention: first column of C positive -> deterministic basis
    sg = np.sign(cb[0])
    sg[sg == 0] = 1.0
    d = np.diag(sg)
    return d @ ab @ d, d @ bb, cb @ d

