"""Identification on demand (chapter 6, section 7.6): sine sweep, N4SID, prediction-error refinement.

Procedure (section 6.5):
1. Excitation (section 6.5.3): linear sine sweep 0 -> 1 kHz at 0.5 kHz/s, 25 V, 6 s, recorded at
   1 kHz.  0.5 kHz/s x 6 s would be 3 kHz; the thesis resolves this itself: "it will take 2 s to
   sweep from 0 to 1 kHz ... the duration of each of the tests is 6 s, meaning that the responses
   repeat every 2 s".  So the sweep is a 2 s up-chirp repeated three times (sawtooth frequency).
   Choice, and a consequence the thesis does not mention: commanded at 1 kHz, the 500-1000 Hz
   half of each chirp aliases, so the voltage sequence the actuators receive is a back-and-forth
   sweep 0 -> 500 -> 0 Hz every 2 s (``sweep_voltage_v`` generates exactly that sequence).
2. Subspace estimate: N4SID (Van Overschee & De Moor 1994, oblique projection of the future
   outputs on the past data along the future inputs, SVD, shift invariance for A and C, then B
   and the initial state by linear least squares with D = 0).  Written by hand: no maintained
   Python N4SID exists in the pinned package set (python-control 0.10.2 has none; SIPPY/nfoursid
   are not in it), so this module implements the textbook algorithm (~40 lines, ``n4sid``).
3. Prediction-error refinement (eq. 6.6): the N4SID model, written as an output-error transfer
   function B(q)/F(q) with its initial filter state, is refined by
   ``scipy.optimize.least_squares`` on the simulated output error (V = mean e^2 / 2, eq. 6.6; for
   an output-error model the one-step predictor is the simulation).
4. Model order 2, 4 or 6 chosen on a half-split (section 6.5.4): first half estimates, second half
   validates; the fit is the NRMSE fit of MATLAB's ``compare`` (initial state estimated):
   fit = 100 (1 - ||y - y_hat|| / ||y - mean(y)||).  The thesis found 4th order at 94-96 %,
   +21.7 % from 2nd to 4th and +0.84 % from 4th to 6th; ``choose_order`` takes the lowest order
   whose fit is within ``order_gain_pct`` (default 1 %) of the best, the same trade-off.
5. The chosen model is returned in a balanced realisation (states of comparable size, so the
   thesis' Q = alpha I weighting is well conditioned) with F = B: the process noise of eq. 7.18 is
   taken as an equivalent input disturbance (imbalance and cutting forces act where the actuator
   acts).  Choice: the thesis' F comes from the identification's noise model, which an
   output-error fit does not produce.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, signal
from scipy.optimize import least_squares

__all__ = ["IdentificationError", "StateSpaceModel", "SweepConfig", "IdentificationResult",
           "sweep_voltage_v", "n4sid", "refine_pem", "fit_pct", "identify", "choose_order",
           "balanced_realisation"]


class IdentificationError(ValueError):
    """Identification refused or failed; the message says why."""


@dataclass(frozen=True)
class StateSpaceModel:
    """Discrete plant x(k+1) = A x + B u + F v, y = C x (eq. 6.4 / 7.18), u [V], y [um front bearing]."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    f: np.ndarray
    sample_period_s: float = 1e-3
    fit_pct: float = math.nan
    source: str = "given"

    def __post_init__(self):
        a = np.atleast_2d(np.asarray(self.a, dtype=float))
        n = a.shape[0]
        b = np.asarray(self.b, dtype=float).reshape(n, 1)
        c = np.asarray(self.c, dtype=float).reshape(1, n)
        f = np.asarray(self.f, dtype=float).reshape(n, 1)
        if a.shape != (n, n):
            raise IdentificationError(f"StateSpaceModel.a has shape {a.shape}: expected square")
        for name, m in (("a", a), ("b", b), ("c", c), ("f", f)):
            if not np.all(np.isfinite(m)):
                raise IdentificationError(f"StateSpaceModel.{name} contains NaN/inf")
        if not (isinstance(self.sample_period_s, (int, float)) and self.sample_period_s > 0):
            raise IdentificationError(f"StateSpaceModel.sample_period_s = {self.sample_period_s!r}: expected > 0 s")
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "f", f)

    @property
    def order(self) -> int:
        return self.a.shape[0]

    def dc_gain_um_per_v(self) -> float:
        return float((self.c @ np.linalg.solve(np.eye(self.order) - self.a, self.b))[0, 0])

    def frequency_response_um_per_v(self, f_hz) -> np.ndarray:
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        eye = np.eye(self.order)
        return np.array([complex((self.c @ np.linalg.solve(np.exp(2j * np.pi * x * self.sample_period_s) * eye
                                                           - self.a, self.b))[0, 0]) for x in f])

    def simulate_um(self, u_v: np.ndarray, x0=None) -> np.ndarray:
        num, den = signal.ss2tf(self.a, self.b, self.c, np.zeros((1, 1)))
        y = signal.lfilter(num[0], den, np.asarray(u_v, dtype=float))
        if x0 is not None:
            y = y + _free_response(self.a, self.c, len(u_v)) @ np.asarray(x0, dtype=float)
        return y

    def to_dict(self) -> dict:
        return {"a": self.a.tolist(), "b": self.b.ravel().tolist(), "c": self.c.ravel().tolist(),
                "f": self.f.ravel().tolist(), "sample_period_s": float(self.sample_period_s),
                "fit_pct": None if not math.isfinite(self.fit_pct) else float(self.fit_pct), "source": self.source}

    @classmethod
    def from_dict(cls, d: dict) -> "StateSpaceModel":
        try:
            fit = d.get("fit_pct")
            return cls(np.array(d["a"], dtype=float), np.array(d["b"], dtype=float), np.array(d["c"], dtype=float),
                       np.array(d.get("f", d["b"]), dtype=float), float(d.get("sample_period_s", 1e-3)),
                       math.nan if fit is None else float(fit), str(d.get("source", "loaded")))
        except (KeyError, TypeError, ValueError) as err:
            raise IdentificationError(f"model record is malformed: {err}") from err


@dataclass(frozen=True)
class SweepConfig:
    """Section 6.5.3: 0-1 kHz linear sweep at 0.5 kHz/s, 25 V, 6 s (three 2 s chirps), 1 kHz."""

    amplitude_v: float = 25.0
    duration_s: float = 6.0
    max_hz: float = 1000.0
    rate_hz_per_s: float = 500.0
    sample_period_s: float = 1e-3
    orders: tuple = (2, 4, 6)
    order_gain_pct: float = 1.0

    def __post_init__(self):
        def bad(name, expected):
            raise IdentificationError(f"SweepConfig.{name} = {getattr(self, name)!r}: expected {expected}")
        ok = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)  # noqa: E731
        if not (ok(self.amplitude_v) and 0 < self.amplitude_v <= 50):
            bad("amplitude_v", "0 < value <= 50 V (thesis: 25 V to protect the actuators)")
        if not (ok(self.duration_s) and 1.0 <= self.duration_s <= 60):
            bad("duration_s", "1 <= value <= 60 s (thesis: 6 s)")
        if not (ok(self.max_hz) and 10 <= self.max_hz <= 1000):
            bad("max_hz", "10 <= value <= 1000 Hz (thesis: 1 kHz)")
        if not (ok(self.rate_hz_per_s) and self.rate_hz_per_s > 0):
            bad("rate_hz_per_s", "> 0 Hz/s (thesis: 500)")
        if not (ok(self.sample_period_s) and 1e-4 <= self.sample_period_s <= 1e-3 + 1e-12):
            bad("sample_period_s", "1e-4 .. 1e-3 s")
        if not (isinstance(self.orders, tuple) and self.orders and all(isinstance(o, int) and 1 <= o <= 12
                                                                         for o in self.orders)):
            bad("orders", "a tuple of model orders 1..12 (thesis: 2, 4, 6)")

    @property
    def samples(self) -> int:
        return int(round(self.duration_s / self.sample_period_s))


def sweep_voltage_v(config: SweepConfig = SweepConfig()) -> np.ndarray:
    """Push-pull voltage sequence of the sweep, one value per control period (see module doc)."""
    n = config.samples
    t = np.arange(n) * config.sample_period_s
    chirp_s = config.max_hz / config.rate_hz_per_s          # 2 s per 0 -> 1 kHz chirp
    tau = np.mod(t, chirp_s)
    phase = 2 * np.pi * 0.5 * config.rate_hz_per_s * tau**2  # integral of f = rate * tau
    return config.amplitude_v * np.sin(phase)


def _hankel(x: np.ndarray, rows: int, cols: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(x, cols)[:rows].copy()


def _free_response(a: np.ndarray, c: np.ndarray, n: int) -> np.ndarray:
    """Rows C A^k, k = 0..n-1 (response to the initial state)."""
    out = np.empty((n, a.shape[0]))
    row = c.reshape(1, -1).copy()
    for k in range(n):
        out[k] = row
        row = row @ a
    return out


def _b_x0_lstsq(a, c, u, y):
    """B and x0 by linear least squares for known A, C and D = 0."""
    n = a.shape[0]
    cols = []
    for m in range(n):
        e = np.zeros((n, 1))
        e[m, 0] = 1.0
        num, den = signal.ss2tf(a, e, c, np.zeros((1, 1)))
        cols.append(signal.lfilter(num[0], den, u))
    phi = np.column_stack(cols + [_free_response(a, c, len(u))])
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


MAX_POLE_RADIUS = 0.99   # time constant >= 0.1 s is not spindle dynamics (first mode 500 Hz, section 6.1)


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
    free = _free_response(a, c, 4 * n + 8) @ x0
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


def _remove_nuisance(u, y, nuisance, fir_taps: int = 80):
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
    free = _free_response(a, c, len(u))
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


@dataclass
class IdentificationResult:
    model: StateSpaceModel
    order: int
    fit_pct_by_order: dict
    n4sid_fit_pct_by_order: dict
    samples: int
    notes: list = field(default_factory=list)
    raw_fit_pct_by_order: dict = field(default_factory=dict)
    inter_sample: "InterSampleModel | None" = None

    def to_dict(self) -> dict:
        return {"order": self.order, "fit_pct": self.model.fit_pct,
                "fit_pct_by_order": {str(k): v for k, v in self.fit_pct_by_order.items()},
                "n4sid_fit_pct_by_order": {str(k): v for k, v in self.n4sid_fit_pct_by_order.items()},
                "raw_fit_pct_by_order": {str(k): v for k, v in self.raw_fit_pct_by_order.items()},
                "samples": self.samples, "dc_gain_um_per_v": self.model.dc_gain_um_per_v(), "notes": self.notes,
                "inter_sample": self.inter_sample.to_dict() if self.inter_sample is not None else None}


def choose_order(fits: dict, gain_pct: float = 1.0) -> int:
    """Lowest order whose validation fit is within ``gain_pct`` of the best (section 6.5.4)."""
    best = max(fits.values())
    for order in sorted(fits):
        if fits[order] >= best - gain_pct:
            return order
    return max(fits, key=fits.get)


def identify(u_v, y_um, config: SweepConfig = SweepConfig(), spindle_hz: float | None = None,
             inter_sample: bool = True) -> IdentificationResult:
    """Estimate on the first half, validate on the second (section 6.5.4), choose the order; the
    chosen order's first-half model is returned (balanced, F = B) with its validation fit.

    ``u_v[k]`` is the voltage applied after the measurement ``y_um[k]`` (controller convention, so
    the model is strictly proper).  ``spindle_hz``: the spindle speed during the sweep (the
    thesis' spindle stood still; the simulated one turns at >= 600 rpm), whose synchronous
    vibration is projected out together with the sensor drift.
    """
    u = np.asarray(u_v, dtype=float).ravel()
    y = np.asarray(y_um, dtype=float).ravel()
    if u.shape != y.shape or u.size < 400:
        raise IdentificationError(f"identify: need equal-length u and y with >= 400 samples, got {u.size}/{y.size}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise IdentificationError("identify: the recorded data contain NaN/inf (sensor dropout during the sweep)")
    if np.std(u) <= 0 or np.std(y) < 1e-6:
        raise IdentificationError("identify: no excitation or no response recorded (is the actuator connected?)")
    ts = config.sample_period_s
    half = u.size // 2
    ue, ye, uv, yv = u[:half], y[:half], u[half:], y[half:]
    ne = nuisance_basis(ue.size, ts, spindle_hz)      # the sin/cos pair spans any phase of the spindle
    nv = nuisance_basis(uv.size, ts, spindle_hz)
    ye_clean = _remove_nuisance(ue, ye, ne)
    fits, fits_n4, fits_raw = {}, {}, {}
    models = {}
    for order in config.orders:
        a, b, c, _, _ = n4sid(ue, ye_clean, order)
        fits_n4[order] = fit_pct(a, b, c, uv, yv, nv) if np.max(np.abs(np.linalg.eigvals(a))) < 1 else -math.inf
        a, b, c = refine_pem(ue, ye, a, b, c, ne)
        fits[order] = fit_pct(a, b, c, uv, yv, nv)
        fits_raw[order] = fit_pct(a, b, c, uv, yv)
        models[order] = (a, b, c)
    order = choose_order(fits, config.order_gain_pct)
    a, b, c = models[order]
    a, b, c = balanced_realisation(a, b, c)
    model = StateSpaceModel(a, b, c, b.copy(), ts, fits[order], f"sweep N4SID+PEM order {order}")
    notes = [f"order {o}: validation fit {fits[o]:.2f} % (N4SID alone {fits_n4[o]:.2f} %, without removing "
             f"drift/spindle vibration {fits_raw[o]:.2f} %)" for o in config.orders]
    grey = None
    if inter_sample:
        try:
            grey = fit_inter_sample_model(u, y, model, ts, spindle_hz)
        except IdentificationError as err:
            notes.append(f"inter-sample grey-box model not available: {err}")
        if grey is not None:
            notes.append(f"inter-sample grey-box model: {grey.mode_hz:.0f} Hz, zeta {grey.damping_ratio:.3f}, "
                         f"amplifier "
                         f"{grey.amplifier_hz:.0f} Hz, dead time {1e3 * grey.delay_s:.2f} ms, validation fit "
                         f"{grey.fit_pct:.2f} %")
            if not grey.fit_pct >= fits[order] - GREY_BOX_TOLERANCE_PCT:
                notes.append(f"inter-sample model rejected: its fit is more than {GREY_BOX_TOLERANCE_PCT} % below the "
                             "black-box model's (the structure does not describe this plant)")
                grey = None
    return IdentificationResult(model, order, {k: round(v, 3) for k, v in fits.items()},
                                {k: round(v, 3) for k, v in fits_n4.items()}, int(u.size), notes,
                                {k: round(v, 3) for k, v in fits_raw.items()}, grey)


GREY_BOX_TOLERANCE_PCT = 2.0


# --------------------------------------------------------------------------------------------
# Grey-box inter-sample model (what the spindle does between two 1 kHz samples)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InterSampleModel:
    """Continuous-time grey-box model: amplifier lag, one spindle mode, dead time (section 6.1-6.3).

        G(s) = K w^2 / (s^2 + 2 zeta w s + w^2) * 1 / (1 + s / w_a) * exp(-s T_d),  u held over Ts.

    The black-box N4SID model describes the plant at the samples only; knives cut between samples
    (at 5000 rpm a 1 ms sample is 30 deg of rotation).  This model, fitted to the same sweep by
    output-error least squares, gives the response at any instant between samples:
    for the held input u(k) = z^k the output at t = k Ts + tau is P(z, tau) z^k with
        P(z, tau) = sum_{j>=0} z^-j [S(tau + j Ts) - S(tau + (j-1) Ts)]
    (S = step response with the dead time), and ``knife_kernel`` turns the harmonics of the
    sampled output into the value at a knife instant.  Structure from the thesis' physics (a
    500 Hz first mode, a 1424 Hz amplifier, ~1 ms response / 2 ms lag), in the spirit of Elmas'
    (2008) grey-box model; parameters from the data.
    """

    gain_um_per_v: float
    mode_hz: float
    damping_ratio: float
    amplifier_hz: float
    delay_s: float
    sample_period_s: float = 1e-3
    fit_pct: float = math.nan

    def _abc(self):
        w, z, wa = 2 * math.pi * self.mode_hz, self.damping_ratio, 2 * math.pi * self.amplifier_hz
        a = np.array([[-wa, 0.0, 0.0], [0.0, 0.0, 1.0], [w * w, -w * w, -2 * z * w]])
        b = np.array([[wa], [0.0], [0.0]])
        c = np.array([[0.0, self.gain_um_per_v, 0.0]])
        return a, b, c

    def step_response_um(self, t_s) -> np.ndarray:
        """Step response S(t) including the dead time (0 before it)."""
        a, b, c = self._abc()
        t = np.asarray(t_s, dtype=float) - self.delay_s
        lam, v = np.linalg.eig(a)
        vi = np.linalg.inv(v)
        cv, vib = (c @ v).ravel(), (vi @ b).ravel()
        tt = np.maximum(t, 0.0)
        # S = C A^-1 (e^{At} - I) B  =  sum_k cv_k vib_k (e^{lam_k t} - 1) / lam_k
        s = ((np.exp(np.multiply.outer(tt, lam)) - 1.0) / lam) @ (cv * vib)
        return np.where(t > 0, s.real, 0.0)

    def discretised(self):
        """Exact ZOH discretisation with the fractional dead time: (num, den) in q^-1."""
        ts = self.sample_period_s
        a, b, c = self._abc()
        d = int(math.floor(self.delay_s / ts + 1e-12))
        eps = self.delay_s - d * ts
        phi, g_tail = _zoh_pair(a, b, ts - eps)
        phi_e, g_eps = _zoh_pair(a, b, eps)
        g_late = g_tail                                  # acts on u(k - d)
        g_early = phi @ np.linalg.solve(phi_e, g_eps) if eps > 0 else np.zeros_like(b)  # e^{A(Ts-eps)} int_0^eps
        phi_full = _zoh_pair(a, b, ts)[0]
        num_l, den = signal.ss2tf(phi_full, g_late, c, np.zeros((1, 1)))
        num_e, _ = signal.ss2tf(phi_full, g_early, c, np.zeros((1, 1)))
        num = np.zeros(len(den) + d + 1)
        num[d:d + len(den)] += num_l[0]
        num[d + 1:d + 1 + len(den)] += num_e[0]
        return num, den

    def simulate_um(self, u_v) -> np.ndarray:
        num, den = self.discretised()
        return signal.lfilter(num, den, np.asarray(u_v, dtype=float))

    def response_at(self, z: complex, tau_s: float, terms: int = 400) -> complex:
        ts = self.sample_period_s
        j = np.arange(terms)
        s_now = self.step_response_um(tau_s + j * ts)
        s_prev = self.step_response_um(tau_s + (j - 1) * ts)
        return complex(np.sum((s_now - s_prev) * z ** (-j.astype(float))))

    def baseband_response(self, omega_rad_s) -> np.ndarray:
        """H_c(w): the component at w itself of the response to a held sampled input e^{i w k Ts}
        (continuous plant x dead time x zero-order hold; the images at w + m 2 pi / Ts excluded)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        ts = self.sample_period_s
        a, b, c = self._abc()
        out = np.empty(w.size, dtype=complex)
        for i, wi in enumerate(w):
            g = complex((c @ np.linalg.solve(1j * wi * np.eye(3) - a, b))[0, 0])
            hold = ts if wi == 0 else (1 - np.exp(-1j * wi * ts)) / (1j * wi)
            out[i] = g * np.exp(-1j * wi * self.delay_s) * hold / ts
        return out

    def kernel_table(self, omega_rad_s: float, harmonics: int, tau_points: int = 21, terms: int = 400):
        """(taus, K[tau, h]) with K = e^{-i h w tau} P(z_h, tau) / H_c(h w), tau in [0, Ts].

        If the *baseband* output (images removed) has harmonics S_h, the output at a sample
        instant + tau is sum_h Re(S_h e^{i h theta(instant + tau)} K_h(tau)).
        """
        ts = self.sample_period_s
        taus = np.linspace(0.0, ts, tau_points)
        j = np.arange(terms)
        tgrid = taus[:, None] + j[None, :] * ts
        ds = self.step_response_um(tgrid) - self.step_response_um(tgrid - ts)     # (tau, j)
        h = np.arange(1, harmonics + 1)
        zpow = np.exp(-1j * np.outer(j, h) * omega_rad_s * ts)                     # z_h^-j  (j, h)
        p = ds @ zpow                                                              # (tau, h)
        hc = self.baseband_response(h * omega_rad_s)
        k = np.exp(-1j * np.outer(taus, h) * omega_rad_s) * p / np.where(np.abs(hc) > 1e-15, hc, 1.0)
        return taus, k

    def alias_fir(self, taps: int = 24, max_fraction: float = 0.95, points: int = 200) -> np.ndarray:
        """FIR a_1..a_M (on u(k-1)..u(k-M)) whose response is P(e^{i w Ts}, 0) - H_c(w): the part of
        the *sampled* output that is the folded images of the hold, not the baseband response."""
        ts = self.sample_period_s
        w = np.linspace(0.0, max_fraction * math.pi / ts, points)
        num, den = self.discretised()
        zinv = np.exp(-1j * w * ts)
        p = np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)
        target = p - self.baseband_response(w)
        m = np.arange(1, taps + 1)
        basis = np.exp(-1j * np.outer(w * ts, m))
        a = np.vstack([basis.real, basis.imag])
        coef, *_ = np.linalg.lstsq(a, np.r_[target.real, target.imag], rcond=None)
        return coef

    def to_dict(self) -> dict:
        return {"gain_um_per_v": self.gain_um_per_v, "mode_hz": self.mode_hz, "damping_ratio": self.damping_ratio,
                "amplifier_hz": self.amplifier_hz, "delay_s": self.delay_s, "sample_period_s": self.sample_period_s,
                "fit_pct": None if not math.isfinite(self.fit_pct) else self.fit_pct}

    @classmethod
    def from_dict(cls, d: dict) -> "InterSampleModel":
        try:
            fit = d.get("fit_pct")
            return cls(float(d["gain_um_per_v"]), float(d["mode_hz"]), float(d["damping_ratio"]),
                       float(d["amplifier_hz"]), float(d["delay_s"]), float(d.get("sample_period_s", 1e-3)),
                       math.nan if fit is None else float(fit))
        except (KeyError, TypeError, ValueError) as err:
            raise IdentificationError(f"inter-sample model record is malformed: {err}") from err


def _zoh_pair(a, b, t):
    n = a.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = a * t, b * t
    e = linalg.expm(aug)
    return e[:n, :n], e[:n, n:]


AMPLIFIER_BANDWIDTH_HZ = 1424.0   # section 6.5.3: measured by Elmas (2008) at -3 dB
FIRST_MODE_HZ = 500.0             # section 6.1 / Figure 6.14: first mode with the 293 g cutterhead


def fit_inter_sample_model(u_v, y_um, black_box: StateSpaceModel, sample_period_s: float = 1e-3,
                           spindle_hz: float | None = None,
                           amplifier_hz: float | None = AMPLIFIER_BANDWIDTH_HZ,
                           mode_hz: float | None = FIRST_MODE_HZ) -> InterSampleModel:
    """Output-error fit of ``InterSampleModel`` on the first half, validation fit on the second.

    ``amplifier_hz`` and ``mode_hz`` are held at the thesis' measured values (1424 Hz, section
    6.5.3; 500 Hz, Figure 6.14) and only gain, damping and dead time are fitted.  Choice, forced by
    the data: samples at 1 kHz cannot tell a mode at f from one at 1000 - f, nor an amplifier lag
    from a dead time (their aliases give the same samples), yet they move the spindle differently
    between the samples.  Fitting them anyway gave 467-533 Hz and 1.2-9 kHz from sweep to sweep.
    ``None`` fits the parameter too.
    """
    u = np.asarray(u_v, dtype=float)
    y = np.asarray(y_um, dtype=float)
    half = u.size // 2
    q = np.linalg.qr(nuisance_basis(half, sample_period_s, spindle_hz))[0]
    fr = black_box.frequency_response_um_per_v(np.linspace(5, 0.49 / sample_period_s, 200))
    f_peak = float(np.linspace(5, 0.49 / sample_period_s, 200)[np.argmax(np.abs(fr))])
    k0 = abs(black_box.dc_gain_um_per_v())

    def make(th):
        fa = float(np.exp(th[3])) if amplifier_hz is None else float(amplifier_hz)
        fn = float(np.exp(th[1])) if mode_hz is None else float(mode_hz)
        return InterSampleModel(float(np.exp(th[0])), fn, float(th[2]), fa, float(th[4]), sample_period_s)

    def resid(th):
        e = make(th).simulate_um(u[:half]) - y[:half]
        return e - q @ (q.T @ e)

    best = None
    lo = [np.log(1e-4), np.log(50.0), 0.01, np.log(100.0), 0.0]
    hi = [np.log(10.0), np.log(2000.0), 0.9, np.log(2e4), 5e-3]
    lag = 0.0
    step = black_box.simulate_um(np.ones(50))
    if k0 > 0:
        lag = float(np.argmax(np.abs(step) >= 0.5 * k0)) * sample_period_s
    for td0 in (max(0.0, lag - 1.0 * sample_period_s), max(0.0, lag - 0.5 * sample_period_s), lag):
        th0 = np.clip([np.log(k0), np.log(max(f_peak, 60.0)), 0.2, np.log(AMPLIFIER_BANDWIDTH_HZ), td0], lo, hi)
        free = np.ones(5, dtype=bool)
        if amplifier_hz is not None:
            free[3] = False
        if mode_hz is not None:
            free[1] = False

        def resid_free(x, th0=th0, free=free):
            th = th0.copy()
            th[free] = x
            return resid(th)
        try:
            sol = least_squares(resid_free, th0[free], bounds=(np.array(lo)[free], np.array(hi)[free]), max_nfev=60,
                                xtol=1e-6, ftol=1e-8)
            full = th0.copy()
            full[free] = sol.x
            sol.x = full
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        raise IdentificationError("inter-sample model: the grey-box fit failed")
    m = make(best.x)
    yh = m.simulate_um(u)
    nv = nuisance_basis(u.size - half, sample_period_s, spindle_hz)
    e = y[half:] - yh[half:]
    coef, *_ = np.linalg.lstsq(nv, e, rcond=None)
    e = e - nv @ coef
    fit = float(100.0 * (1.0 - np.linalg.norm(e) / max(np.linalg.norm(y[half:] - np.mean(y[half:])), 1e-12)))
    return InterSampleModel(m.gain_um_per_v, m.mode_hz, m.damping_ratio, m.amplifier_hz, m.delay_s,
                            sample_period_s, fit)
