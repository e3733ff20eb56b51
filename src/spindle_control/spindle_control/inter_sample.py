"""Grey-box model of the spindle between two samples: amplifier lag, one mode, dead time (sections 6.1-6.3).

    G(s) = K w^2 / (s^2 + 2 zeta w s + w^2) * 1 / (1 + s / w_a) * exp(-s T_d),  u held over Ts.

The black-box model describes the plant at the samples only; the knives cut between them (at
5000 rpm a 1 ms sample is 30 deg).  ``InterSampleModel`` gives the response at any instant:
``kernel_table`` maps the harmonics of the baseband output to the value at a knife instant and
``alias_fir`` is the part of the sampled output made of the folded images of the hold.
``fit_inter_sample_model`` fits gain, damping and dead time to the sweep with the amplifier
(1424 Hz) and the mode (500 Hz) held at the thesis' values.  Derivation and the reasons for
these choices: docs/controller/inter-sample.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal
from scipy.optimize import least_squares

from .plant_model import IdentificationError, StateSpaceModel
from .subspace import nuisance_basis

__all__ = ["InterSampleModel", "fit_inter_sample_model", "AMPLIFIER_BANDWIDTH_HZ", "FIRST_MODE_HZ"]


@dataclass(frozen=True)
class InterSampleModel:
    """Continuous-time grey-box model G(s) of the module docstring; the response at any instant.

    For the held input u(k) = z^k the output at t = k Ts + tau is P(z, tau) z^k with
    P(z, tau) = sum_{j>=0} z^-j [S(tau + j Ts) - S(tau + (j-1) Ts)], S the step response with the
    dead time (docs/controller/inter-sample.md).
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

    ``amplifier_hz`` and ``mode_hz`` are held (1424 Hz, section 6.5.3; 500 Hz, Figure 6.14) and only
    gain, damping and dead time are fitted: 1 kHz samples cannot tell a mode at f from one at
    1000 - f, nor an amplifier lag from a dead time (docs/controller/inter-sample.md).  ``None``
    fits the parameter too.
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
