"""What happens between two samples, identified from a sweep whose probes were read M times a period.

At 1 kHz a knife at 5000 rpm moves 30 deg per sample, and the zero-order hold excites images of
every harmonic above the Nyquist frequency, so "zero error at the samples" is not "zero error where
the knife cuts".  Samples at the control rate cannot show what happens between them (a mode at f
and one at 1/Ts - f, an amplifier lag and a dead time give the same samples), so this model is
identified from probe readings taken M times per period during the sweep (``SpindleSample``'s
``eddy_*_sub_um``), with no assumed structure:

    y(k Ts + tau_j) = sum_{m=0}^{L-1} g_j[m] u(k - m),   tau_j = j Ts / M,  j = 1..M

(u(k) held over [k Ts, (k+1) Ts); the lifted system of the sampled plant, one FIR per phase, least
squares with sensor drift and spindle-synchronous vibration fitted jointly; the length L with the
best validation fit on the second half of the sweep, then re-estimated on the whole sweep).  For u(k) = z^k the
output at k Ts + tau is P(z, tau) z^k, P(z, tau_j) = sum_m g_j[m] z^-m.  f(tau) = P(z, tau)
e^{-i w tau} is Ts-periodic; its Fourier coefficients are the hold's images, its mean is the
baseband response H_c(w), and its trigonometric interpolation gives P at any tau.
``kernel_table`` and ``alias_fir`` (per speed, at the learned harmonics) are what the controller
uses (docs/controller/inter-sample.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .plant_model import IdentificationError
from .subspace import nuisance_basis

__all__ = ["InterSampleModel", "fit_inter_sample_model", "FIR_TAPS", "PROBE_SOURCE"]

PROBE_SOURCE = "sub-period probe readings"

# FIR lengths tried [periods]; the validation fit chooses (80 ms: a 350 Hz mode with damping 0.05 has
# decayed to 2e-4; a short FIR has less estimation noise where the plant settles sooner)
FIR_TAPS = (10, 15, 20, 30, 40, 60, 80)
ALIAS_TAPS = 48     # the alias FIR on the applied voltage: exact at up to 23 harmonics (>= 1240 rpm at 1 kHz)


@dataclass(frozen=True, eq=False)
class InterSampleModel:
    """The lifted FIR model of the module docstring.

    Parameters
    ----------
    taps : ndarray, shape (M, L)
        g_j[m] [um/V]: row j - 1 is the response at tau_j = j Ts / M after the sample to u(k - m).
    sample_period_s : float
        Ts.
    fit_pct : float
        Validation fit (second half of the sweep), mean over the phases.
    fit_pct_by_phase : tuple
        The same per phase tau_1 .. tau_M.
    source : str
        Where the taps come from: ``PROBE_SOURCE`` (fitted to sub-period probe readings) or the
        identified model's ZOH equivalent (``zoh_equivalent.MODEL_SOURCE``).
    """

    taps: np.ndarray
    sample_period_s: float = 1e-3
    fit_pct: float = math.nan
    fit_pct_by_phase: tuple = field(default=())
    source: str = PROBE_SOURCE

    def __post_init__(self):
        g = np.asarray(self.taps, dtype=float)
        if g.ndim != 2 or g.shape[0] < 2 or g.shape[1] < 2 or not np.all(np.isfinite(g)):
            raise IdentificationError(f"InterSampleModel.taps: expected a finite (phases >= 2, taps >= 2) array, "
                                      f"got shape {g.shape}")
        if not (math.isfinite(self.sample_period_s) and self.sample_period_s > 0):
            raise IdentificationError(f"InterSampleModel.sample_period_s = {self.sample_period_s}: expected > 0 s")
        object.__setattr__(self, "taps", g)

    @property
    def phases(self) -> int:
        return self.taps.shape[0]

    @property
    def phase_times_s(self) -> np.ndarray:
        """tau_j = j Ts / M, j = 1..M."""
        return np.arange(1, self.phases + 1) * self.sample_period_s / self.phases

    def simulate_um(self, u_v) -> np.ndarray:
        """(N, M): the response at k Ts + tau_j to the held inputs u(0..N-1) from rest."""
        u = np.asarray(u_v, dtype=float)
        return np.column_stack([np.convolve(u, g)[:u.size] for g in self.taps])

    def step_response_um(self, steps: int = 20) -> np.ndarray:
        """Response to a unit step at t = 0 at every k Ts + tau_j, flattened in time order."""
        return np.cumsum(self.taps[:, :steps], axis=1).T.ravel()

    def delay_s(self, fraction: float = 0.05) -> float:
        """First instant the step response reaches ``fraction`` of its final value (dead time for 5 %,
        the lag for 50 %), linearly interpolated between the phase instants."""
        s = self.step_response_um(self.taps.shape[1])
        final = float(np.sum(self.taps[-1]))
        t = np.arange(1, s.size + 1) * self.sample_period_s / self.phases
        if final == 0:
            return math.nan
        r = s / final
        i = int(np.argmax(r >= fraction))
        if r[i] < fraction:
            return math.nan
        if i == 0:
            return float(t[0] * fraction / r[0]) if r[0] > 0 else float(t[0])
        return float(t[i - 1] + (fraction - r[i - 1]) / (r[i] - r[i - 1]) * (t[i] - t[i - 1]))

    def _periodic(self, omega_rad_s: np.ndarray) -> np.ndarray:
        """f(tau_j) = P(z, tau_j) e^{-i w tau_j} (rows: frequencies, columns: tau_1..tau_M)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        m = np.arange(self.taps.shape[1])
        zpow = np.exp(-1j * np.outer(m, w) * self.sample_period_s)            # z^-m  (taps, freq)
        p = (self.taps @ zpow).T                                               # (freq, M)
        return p * np.exp(-1j * np.outer(w, self.phase_times_s))

    def baseband_response(self, omega_rad_s) -> np.ndarray:
        """H_c(w): the component at w itself of the response to the held input e^{i w k Ts} (the mean
        of f over the period; images at w + 2 pi n / Ts excluded)."""
        return self._periodic(omega_rad_s).mean(axis=1)

    def response_at(self, omega_rad_s, tau_s) -> np.ndarray:
        """P(e^{i w Ts}, tau) for tau in [0, Ts] (trigonometric interpolation of f between the phases)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
        return self._interpolate(self._periodic(w), tau) * np.exp(1j * np.outer(w, tau))

    def _interpolate(self, f: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """f at ``tau`` from its M samples at tau_1..tau_M = Ts (f(0) = f(Ts)): (freq, len(tau))."""
        mm = self.phases
        ordered = np.roll(f, 1, axis=1)                    # samples at 0, Ts/M, .., (M-1) Ts/M
        coef = np.fft.fft(ordered, axis=1) / mm
        n = np.fft.fftfreq(mm, 1.0 / mm)                  # image index
        arg = 2j * np.pi * np.outer(n, tau) / self.sample_period_s
        basis = np.exp(arg)
        if mm % 2 == 0:                                   # the Nyquist image: a cosine, not one exponential
            basis[mm // 2] = np.cos(np.pi * mm * tau / self.sample_period_s)
        return coef @ basis

    def kernel_table(self, omega_rad_s: float, harmonics: int, tau_points: int = 21):
        """(taus, K[tau, h]) with K = e^{-i h w tau} P(z_h, tau) / H_c(h w), tau in [0, Ts].

        If the *baseband* output (images removed) has harmonics S_h, the output at a sample
        instant + tau is sum_h Re(S_h e^{i h theta(instant + tau)} K_h(tau)).
        """
        taus = np.linspace(0.0, self.sample_period_s, tau_points)
        h = np.arange(1, harmonics + 1) * float(omega_rad_s)
        f = self._periodic(h)
        hc = f.mean(axis=1)
        k = self._interpolate(f, taus) / np.where(np.abs(hc) > 1e-15, hc, 1.0)[:, None]
        return taus, k.T

    def alias_fir(self, harmonics_rad_s=None, taps: int = ALIAS_TAPS, max_fraction: float = 0.95,
                  points: int = 200, band_weight: float = 0.01) -> np.ndarray:
        """FIR a_1..a_T (on u(k-1)..u(k-T)) whose response is A(w) = P(e^{i w Ts}, 0) - H_c(w): the part
        of the *sampled* output that is the folded images of the hold, not the baseband response.

        H_c contains fractional delays (e^{-i w tau_j}), which no short FIR follows up to the Nyquist
        frequency; what the learning needs is A at the spindle harmonics it learns.  With
        ``harmonics_rad_s`` the least squares fits A there (weight 1, and A(0) = 0) and over the band
        with ``band_weight`` only (regular in between); without, over the band alone.
        """
        ts = self.sample_period_s
        w = np.linspace(0.0, max_fraction * math.pi / ts, points)
        weights = np.ones(points)
        if harmonics_rad_s is not None:
            h = np.asarray(harmonics_rad_s, dtype=float).ravel()
            w = np.r_[0.0, h, w]
            weights = np.r_[1.0, np.ones(h.size), np.full(points, band_weight)]
        zinv = np.exp(-1j * w * ts)
        sampled = zinv * np.polyval(self.taps[-1][::-1], zinv)      # y(k) = sum g_M[m] u(k - 1 - m)
        target = (sampled - self.baseband_response(w)) * weights
        m = np.arange(1, taps + 1)
        basis = np.exp(-1j * np.outer(w * ts, m)) * weights[:, None]
        a = np.vstack([basis.real, basis.imag])
        coef, *_ = np.linalg.lstsq(a, np.r_[target.real, target.imag], rcond=None)
        return coef

    def to_dict(self) -> dict:
        return {"taps_um_per_v": self.taps.tolist(), "sample_period_s": self.sample_period_s,
                "fit_pct": None if not math.isfinite(self.fit_pct) else self.fit_pct,
                "fit_pct_by_phase": list(self.fit_pct_by_phase), "source": self.source}

    @classmethod
    def from_dict(cls, d: dict) -> "InterSampleModel":
        try:
            fit = d.get("fit_pct")
            return cls(np.asarray(d["taps_um_per_v"], dtype=float), float(d.get("sample_period_s", 1e-3)),
                       math.nan if fit is None else float(fit), tuple(float(v) for v in d.get("fit_pct_by_phase", ())),
                       str(d.get("source", PROBE_SOURCE)))
        except (KeyError, TypeError, ValueError) as err:
            raise IdentificationError(f"inter-sample model record is malformed (expected taps_um_per_v, "
                                      f"the lifted FIR of a probe-oversampled sweep): {err}") from err


def _fir_regressors(u: np.ndarray, taps: int) -> np.ndarray:
    """Rows k: u(k), u(k-1), .., u(k-taps+1) (zeros before the record)."""
    return np.lib.stride_tricks.sliding_window_view(np.r_[np.zeros(taps - 1), u], taps)[:, ::-1]


def fit_inter_sample_model(u_v, y_sub_um, sample_period_s: float = 1e-3, spindle_hz: float | None = None,
                           taps: tuple = FIR_TAPS) -> InterSampleModel:
    """The lifted FIR model: each length in ``taps`` estimated on the first half of the sweep and
    validated on the second (section 6.5.4), the best re-estimated on the whole sweep.

    Parameters
    ----------
    u_v : array_like, shape (N,)
        u[k], the voltage applied after sample k (held over the period that follows).
    y_sub_um : array_like, shape (N, M)
        Row k: the vertical displacement [um] at the M instants within the period that sample k
        closes (the last column is sample k itself); a NaN row = not read (left out).
    sample_period_s : float
    spindle_hz : float, optional
        Spindle speed during the sweep: its synchronous vibration is fitted jointly (as the drift).
    taps : tuple of int
        FIR lengths L [periods] to choose from.

    Returns
    -------
    InterSampleModel
        With the validation fit of the chosen length.
    """
    u = np.asarray(u_v, dtype=float).ravel()
    ys = np.asarray(y_sub_um, dtype=float)
    if ys.ndim != 2 or ys.shape[0] != u.size or ys.shape[1] < 2:
        raise IdentificationError(f"inter-sample model: need u (N,) and probe sub-samples (N, M >= 2), got "
                                  f"{u.shape} and {ys.shape}")
    lmax = max(taps)
    # period p (u[p] held) is closed by sample p + 1: y(p Ts + tau_j) = ys[p + 1, j - 1]; rows of a
    # sample without sub-samples (NaN, e.g. the first) are left out
    x = _fir_regressors(u[:-1], lmax)[lmax:]
    y = ys[1:][lmax:]
    ok = np.all(np.isfinite(y), axis=1)
    if np.count_nonzero(~ok) > 0.1 * ok.size:
        raise IdentificationError(f"inter-sample model: {np.count_nonzero(~ok)} of {ok.size} samples lack "
                                  "finite probe sub-samples")
    x, y = x[ok], y[ok]
    n = x.shape[0]
    if n < 8 * lmax:
        raise IdentificationError(f"inter-sample model: {u.size} samples are too few for {lmax} FIR taps")
    half = n // 2
    ne, nv = nuisance_basis(half, sample_period_s, spindle_hz), nuisance_basis(n - half, sample_period_s, spindle_hz)
    dev = np.maximum(np.linalg.norm(y[half:] - y[half:].mean(axis=0), axis=0), 1e-12)
    best = None
    for L in sorted(taps):
        coef, *_ = np.linalg.lstsq(np.column_stack([x[:half, :L], ne]), y[:half], rcond=None)
        e = y[half:] - x[half:, :L] @ coef[:L]
        c2, *_ = np.linalg.lstsq(nv, e, rcond=None)
        fits = 100.0 * (1.0 - np.linalg.norm(e - nv @ c2, axis=0) / dev)
        if best is None or np.mean(fits) > np.mean(best[1]):
            best = (L, fits)
    L, fits = best
    coef, *_ = np.linalg.lstsq(np.column_stack([x[:, :L], nuisance_basis(n, sample_period_s, spindle_hz)]), y,
                               rcond=None)
    return InterSampleModel(coef[:L].T, sample_period_s, float(np.mean(fits)), tuple(round(float(f), 3) for f in fits))
