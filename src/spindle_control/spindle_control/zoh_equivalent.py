"""Between the samples from the identified discrete model alone: its continuous-time (ZOH) equivalent.

A driver that reads its probes once per period gives nothing between the samples.  What the
controller can still use is the identified model x(k+1) = A x(k) + B u(k), y = C x (eq. 6.4 without
the noise), taken as the sampled form of a continuous plant x' = A_c x + B_c u under the zero-order
hold:

    A = e^{A_c Ts},   B = (int_0^Ts e^{A_c s} ds) B_c

so that at tau in (0, Ts] after sample k (u(k) held)

    x(k Ts + tau) = e^{A_c tau} x(k) + (int_0^tau e^{A_c s} ds) B_c u(k)

With A = V diag(lambda_i) V^-1 and r = tau / Ts this needs no explicit logarithm:

    e^{A_c tau} = V diag(lambda_i^r) V^-1
    (int_0^tau e^{A_c s} ds) B_c = V diag((lambda_i^r - 1) / (lambda_i - 1)) V^-1 B

(principal powers; the ratio is r where lambda_i = 1).  A complex pair has a real logarithm on the
principal branch (a mode below the Nyquist frequency).  A real negative eigenvalue has none: its
logarithms ln|lambda| +- i pi (2 n + 1) are modes at odd multiples of the Nyquist frequency, and the
samples cannot tell which.  Here it is taken as the mean of the two branches +- i pi, a damped
oscillation at the Nyquist frequency, lambda^r -> |lambda|^r cos(pi r) (the same choice as the
trigonometric interpolation's Nyquist term in ``inter_sample``); the eigenvalue at 0 (a pure delay
of a whole sample) gives 0 between the samples.  What none of this can show: a mode at f and one at
1/Ts - f, or a dead time within the period, give the same samples (docs/controller/inter-sample.md).

The result is an ``InterSampleModel`` (the lifted FIR, one row per instant j Ts / M), so the kernel,
the alias FIR and the target placement use it as they use one identified from sub-period readings:

    g_j[0] = C Psi(tau_j) B,   g_j[m] = C Phi(tau_j) A^(m-1) B   (m >= 1)

with Phi = e^{A_c tau}, Psi the ratio above; g_M is the model's own impulse response.
"""
from __future__ import annotations

import math

import numpy as np

from .inter_sample import InterSampleModel
from .plant_model import IdentificationError, StateSpaceModel

__all__ = ["zoh_inter_sample_model", "fractional_transition", "PHASES", "MODEL_SOURCE"]

PHASES = 10                  # instants per period (as a 10 kHz probe read-out; the kernel interpolates between)
MODEL_SOURCE = "zoh equivalent of the identified model"
_MAX_CONDITION = 1e10        # eigenvector matrix: beyond this A is taken as defective (no diagonal form)
_DECAY = 1e-5                # the FIR is cut where the slowest mode has decayed to this


def fractional_transition(a, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Psi) at tau = ratio Ts: Phi = e^{A_c tau}, Psi = (int_0^tau e^{A_c s} ds)(int_0^Ts e^{A_c s} ds)^-1.

    Parameters
    ----------
    a : array_like, shape (n, n)
        The discrete A (ZOH sampled at Ts).
    ratio : float
        tau / Ts in [0, 1].

    Returns
    -------
    tuple of ndarray
        Phi and Psi, real (n, n); Phi(1) = A, Psi(1) = I, Phi(0) = I, Psi(0) = 0.

    Raises
    ------
    IdentificationError
        When A has no diagonal form (eigenvector matrix condition above 1e10).
    """
    a = np.asarray(a, dtype=float)
    r = float(ratio)
    if not 0.0 <= r <= 1.0:
        raise IdentificationError(f"fractional_transition: ratio = {r}: expected 0 <= tau / Ts <= 1")
    lam, v = np.linalg.eig(a)
    if not np.all(np.isfinite(lam)) or np.linalg.cond(v) > _MAX_CONDITION:
        raise IdentificationError("zoh equivalent: the identified A has no diagonal form (repeated eigenvalues)")
    p = np.empty(lam.size, dtype=complex)
    for i, z in enumerate(lam):
        if abs(z) < 1e-300:
            p[i] = 1.0 if r == 0.0 else 0.0
        elif abs(z.imag) <= 1e-12 * max(1.0, abs(z)) and z.real < 0:   # no real log: mean of the +- i pi branches
            p[i] = abs(z.real) ** r * math.cos(math.pi * r)
        else:
            p[i] = z ** r                                                 # principal branch
    near_one = np.abs(lam - 1.0) < 1e-9
    q = np.where(near_one, r, (p - 1.0) / np.where(near_one, 1.0, lam - 1.0))
    vinv = np.linalg.inv(v)
    phi = (v * p) @ vinv
    psi = (v * q) @ vinv
    return phi.real.copy(), psi.real.copy()


def zoh_inter_sample_model(model: StateSpaceModel, phases: int = PHASES, taps: int | None = None) -> InterSampleModel:
    """The lifted FIR of the module docstring from the identified model alone.

    Parameters
    ----------
    model : StateSpaceModel
        The identified (A, B, C), strictly proper, sampled with the driver's hold.
    phases : int
        M, instants per period (tau_j = j Ts / M).
    taps : int, optional
        FIR length [periods]; default: until the slowest mode has decayed to 1e-5 (10..400).

    Returns
    -------
    InterSampleModel
        ``source`` = ``MODEL_SOURCE``; its fit is the model's (at the samples it is the model).

    Raises
    ------
    IdentificationError
        When the model is unstable or A has no diagonal form.
    """
    a, b, c = (np.asarray(m, dtype=float) for m in (model.a, model.b, model.c))
    b, c = b.reshape(-1), c.reshape(-1)
    rho = float(np.max(np.abs(np.linalg.eigvals(a))))
    if not rho < 1.0:
        raise IdentificationError(f"zoh equivalent: the identified model is not stable (spectral radius {rho:.4f})")
    if phases < 2:
        raise IdentificationError(f"zoh equivalent: phases = {phases}: expected >= 2")
    if taps is None:
        taps = 10 if rho < _DECAY ** 0.1 else int(min(400, max(10, math.ceil(math.log(_DECAY) / math.log(rho)))))
    powers = np.empty((taps, a.shape[0]))              # A^(m-1) B, m = 1..taps-1 (row 0 unused)
    x = b.copy()
    for m in range(1, taps):
        powers[m] = x
        x = a @ x
    g = np.empty((phases, taps))
    for j in range(1, phases + 1):
        phi, psi = fractional_transition(a, j / phases)
        g[j - 1, 0] = c @ psi @ b
        g[j - 1, 1:] = powers[1:] @ (c @ phi)
    return InterSampleModel(g, model.sample_period_s, model.fit_pct, (), MODEL_SOURCE)


def _powers(lam: np.ndarray, x: np.ndarray) -> np.ndarray:
    """lambda^x = |lambda|^x e^{i arg(lambda) x} (principal branch; arg = pi on the negative real axis),
    (modes, len(x)); 0 where lambda = 0 and x > 0."""
    mag, arg = np.abs(lam)[:, None], np.angle(lam)[:, None]
    with np.errstate(divide="ignore"):
        logm = np.where(mag > 1e-300, np.log(np.maximum(mag, 1e-300)), -np.inf)
    out = np.exp(logm * x[None, :]) * np.exp(1j * arg * x[None, :])
    return np.where(np.isfinite(logm) | (x[None, :] == 0), out, 0.0)


def delayed_zoh_inter_sample_model(model: StateSpaceModel, delay_s: float, phases: int = PHASES,
                                   taps: int | None = None) -> InterSampleModel:
    """The ZOH equivalent of a plant G(s) e^{-s D}: its response starts ``delay_s`` after the input steps.

    G's sampled residues are the identified ones advanced by D, rho'_i = rho_i lambda_i^{D/Ts}, so
    that the samples of the delayed plant equal the model's for every tap m > D / Ts; the first
    taps (the response within the dead time) are what D decides.  The pulse response of G at t
    after the pulse began is sum_i rho'_i (lambda_i^{t/Ts} - 1) / (lambda_i - 1) for t <= Ts and
    sum_i rho'_i lambda_i^{t/Ts - 1} after (real part: a real negative eigenvalue counts as the mean
    of its two Nyquist branches); g_j[m] = p_G(m Ts + tau_j - D).  D = 0 is ``zoh_inter_sample_model``.
    """
    a, b, c = (np.asarray(m, dtype=float) for m in (model.a, model.b, model.c))
    ts = model.sample_period_s
    lam, v = np.linalg.eig(a)
    if np.linalg.cond(v) > _MAX_CONDITION:
        raise IdentificationError("zoh equivalent: the identified A has no diagonal form (repeated eigenvalues)")
    rho = float(np.max(np.abs(lam)))
    if not rho < 1.0:
        raise IdentificationError(f"zoh equivalent: the identified model is not stable (spectral radius {rho:.4f})")
    if taps is None:
        taps = 10 if rho < _DECAY ** 0.1 else int(min(400, max(10, math.ceil(math.log(_DECAY) / math.log(rho)))))
    res = (c.reshape(1, -1) @ v).ravel() * np.linalg.solve(v, b.reshape(-1, 1)).ravel()
    adv = res * _powers(lam, np.array([delay_s / ts]))[:, 0]
    t = (np.arange(taps)[None, :] * ts + (np.arange(1, phases + 1) * ts / phases)[:, None] - delay_s) / ts
    flat = t.ravel()
    inside = (flat >= 0) & (flat <= 1)
    after = flat > 1
    near_one = np.abs(lam - 1.0) < 1e-9
    den = np.where(near_one, 1.0, lam - 1.0)[:, None]
    pw_in = _powers(lam, np.where(inside, flat, 0.0))
    first = np.where(near_one[:, None], np.where(inside, flat, 0.0)[None, :], (pw_in - 1.0) / den)
    later = _powers(lam, np.where(after, flat - 1.0, 0.0))
    p = np.where(inside[None, :], first, 0.0) + np.where(after[None, :], later, 0.0)
    g = np.real(adv @ p).reshape(phases, taps)
    return InterSampleModel(g, ts, model.fit_pct, (), MODEL_SOURCE)
