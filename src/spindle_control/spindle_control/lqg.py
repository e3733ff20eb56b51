"""LQG tracking controller with integral action (section 7.3, eq. 7.7-7.22).

``design_lqg``: augmented plant x_hat = [x; i] with i(k+1) = i(k) + r(k) - C x(k) (eq. 7.8-7.10),
discrete LQR with Q = alpha I, R = beta I (eq. 7.12-7.15, ``control.dlqr``), K_r = 1 / static
gain by default (eq. 7.16-7.17), steady-state Kalman filter with V = rho F^T F, Z = gamma C C^T
(eq. 7.18-7.21, ``control.dlqe``).  Controllability and observability are checked and refused
with a clear error.  ``LqgCompensator``: eq. 7.22 per sample on preallocated buffers (a few
microseconds), the filter run on the voltage actually applied, the integrator frozen while
saturated, the "current" estimator x_e(k|k) by default (one sample less delay than the
predictor of eq. 7.19).  Where the thesis' printed equations are wrong (eq. 7.10a, 7.14, 7.20,
7.22a) and what is used instead: docs/controller/lqg-errata.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from .plant_model import StateSpaceModel

__all__ = ["LqgDesignError", "NotControllableError", "NotObservableError", "LqgGains", "design_lqg",
           "LqgCompensator", "closed_loop_matrices", "check_controllable", "check_observable"]


class LqgDesignError(ValueError):
    """The LQG design was refused; the message says why."""


class NotControllableError(LqgDesignError):
    """(A, B) or the integral-augmented pair is not controllable (eq. 7.14 has no unique solution)."""


class NotObservableError(LqgDesignError):
    """(A, C) is not observable (eq. 7.20 has no unique solution)."""


def _rank_report(m: np.ndarray, rtol: float = 1e-9):
    s = np.linalg.svd(m, compute_uv=False)
    tol = rtol * (s[0] if s.size else 0.0)
    return int(np.sum(s > tol)), float(s[-1] / s[0]) if s.size and s[0] > 0 else 0.0


def check_controllable(a, b, what: str = "(A, B)", rtol: float = 1e-9) -> None:
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    n = a.shape[0]
    rank, cond = _rank_report(np.asarray(control.ctrb(a, b)), rtol)
    if rank < n:
        raise NotControllableError(f"{what} is not controllable: rank(ctrb) = {rank} < {n} states "
                                   f"(smallest/largest singular value {cond:.2e}); the actuator cannot move every "
                                   "state of the model - re-identify or reduce the model order")


def check_observable(a, c, what: str = "(A, C)", rtol: float = 1e-9) -> None:
    a, c = np.atleast_2d(a), np.atleast_2d(c)
    n = a.shape[0]
    rank, cond = _rank_report(np.asarray(control.obsv(a, c)), rtol)
    if rank < n:
        raise NotObservableError(f"{what} is not observable: rank(obsv) = {rank} < {n} states "
                                 f"(smallest/largest singular value {cond:.2e}); the eddy-current sensors cannot see "
                                 "every state of the model - re-identify or reduce the model order")


@dataclass(frozen=True)
class LqgGains:
    """Everything the compensator needs, plus the design inputs (for status and the knowledge base)."""

    model: StateSpaceModel
    kx: np.ndarray            # (n,)
    ki: float
    kr: float
    l_gain: np.ndarray        # (n,) predictor gain L of eq. 7.19/7.21
    m_gain: np.ndarray        # (n,) measurement-update gain M (L = A M)
    alpha: float
    beta: float
    rho: float
    gamma: float
    integral: bool
    current_estimator: bool
    controller_poles: np.ndarray
    estimator_poles: np.ndarray

    def summary(self) -> dict:
        return {"alpha": self.alpha, "beta": self.beta, "rho": self.rho, "gamma": self.gamma, "kr": self.kr,
                "ki": self.ki, "kx": self.kx.tolist(), "l": self.l_gain.tolist(), "integral": self.integral,
                "current_estimator": self.current_estimator,
                "max_controller_pole_abs": float(np.max(np.abs(self.controller_poles))),
                "max_estimator_pole_abs": float(np.max(np.abs(self.estimator_poles)))}


def _positive(name, value):
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise LqgDesignError(f"design_lqg.{name} = {value!r}: expected a finite number > 0")


def design_lqg(model: StateSpaceModel, alpha: float = 1.0, beta: float = 1.0, rho: float = 1.0,
               gamma: float = 1.0, kr: float | None = None, integral: bool = True,
               current_estimator: bool = True) -> LqgGains:
    """Riccati designs of section 7.3 (see module docstring)."""
    for name, v in (("alpha", alpha), ("beta", beta), ("rho", rho), ("gamma", gamma)):
        _positive(name, v)
    if kr is not None and not (isinstance(kr, (int, float)) and math.isfinite(kr)):
        raise LqgDesignError(f"design_lqg.kr = {kr!r}: expected a finite number or None (static-gain inverse)")
    a, b, c, f = model.a, model.b, model.c, model.f
    n = model.order
    check_controllable(a, b)
    check_observable(a, c)
    a_aug = np.block([[a, np.zeros((n, 1))], [-c, np.ones((1, 1))]])   # eq. 7.10a with the integrator's 1
    b_aug = np.vstack([b, np.zeros((1, 1))])
    check_controllable(a_aug, b_aug, "the integral-augmented pair (A_hat, B_hat) of eq. 7.10 "
                                     "(a plant zero at z = 1 blocks integral action)")
    k, _, e_ctrl = control.dlqr(a_aug, b_aug, alpha * np.eye(n + 1), beta * np.eye(1))   # eq. 7.12-7.15
    k = np.asarray(k).ravel()
    kx, ki = k[:n].copy(), float(k[n])
    if not integral:        # Figure 7.8: the same design with K_i set to zero
        ki = 0.0
        e_ctrl = np.linalg.eigvals(a - b @ kx.reshape(1, n))
        if np.max(np.abs(e_ctrl)) >= 1.0:
            raise LqgDesignError("with K_i = 0 the state feedback K_x alone does not stabilise the model")
    dc = float((c @ np.linalg.solve(np.eye(n) - a, b))[0, 0])
    if abs(dc) < 1e-12:
        raise LqgDesignError("the model has zero static gain: no reference feedforward K_r can be formed")
    kr_v = 1.0 / dc if kr is None else float(kr)
    v = rho * float((f.T @ f)[0, 0])             # V = rho F^T F (section 7.3.3)
    z = gamma * float((c @ c.T)[0, 0])           # Z = gamma C C^T
    if v <= 0:
        raise LqgDesignError("V = rho F^T F is zero: the noise input matrix F of the model is all zeros")
    # eq. 7.20-7.21; F sqrt(V) with unit covariance keeps F V F^T bitwise symmetric for dlqe's check
    l_gain, p, e_est = control.dlqe(a, f * math.sqrt(v / float((f.T @ f)[0, 0])) * math.sqrt(float((f.T @ f)[0, 0])),
                                    c, np.eye(1), z * np.eye(1))
    l_gain = np.asarray(l_gain).ravel()
    m_gain = (p @ c.T / (float((c @ p @ c.T)[0, 0]) + z)).ravel()
    return LqgGains(model, kx, ki, kr_v, l_gain, m_gain, float(alpha), float(beta), float(rho), float(gamma),
                    bool(integral), bool(current_estimator), np.asarray(e_ctrl), np.asarray(e_est))


def closed_loop_matrices(g: LqgGains):
    """Closed loop of model + compensator as x+ = Acl x + B_r r + B_u v, y = C_cl x.

    State [x (plant model), x_e (estimator predictor), i]; inputs r (reference on K_r path and
    integrator, same sample) and v (an extra voltage added to u, e.g. the learning term).
    """
    m = g.model
    a, b, c = m.a, m.b, m.c
    n = m.order
    kx = g.kx.reshape(1, n)
    mg = g.m_gain.reshape(n, 1) if g.current_estimator else np.zeros((n, 1))
    lg = g.l_gain.reshape(n, 1)
    # x_e(k|k) = (I - M C) x_e + M C x ;  u = -Kx x_e(k|k) - Ki i + Kr r + v
    ux = -kx @ mg @ c
    ue = -kx @ (np.eye(n) - mg @ c)
    ui = np.array([[-g.ki]])
    big_a = np.zeros((2 * n + 1, 2 * n + 1))
    big_a[:n, :n] = a + b @ ux
    big_a[:n, n:2 * n] = b @ ue
    big_a[:n, 2 * n:] = b @ ui
    if g.current_estimator:
        # x_e+ = A x_e(k|k) + B u = A (I - M C) x_e + A M C x + B u
        big_a[n:2 * n, :n] = a @ mg @ c + b @ ux
        big_a[n:2 * n, n:2 * n] = a @ (np.eye(n) - mg @ c) + b @ ue
    else:
        big_a[n:2 * n, :n] = lg @ c + b @ ux
        big_a[n:2 * n, n:2 * n] = a - lg @ c + b @ ue
    big_a[n:2 * n, 2 * n:] = b @ ui
    if g.integral:
        big_a[2 * n, :n] = -c
        big_a[2 * n, 2 * n] = 1.0
    b_r = np.zeros((2 * n + 1, 1))
    b_r[:n] = b * g.kr
    b_r[n:2 * n] = b * g.kr
    if g.integral:
        b_r[2 * n, 0] = 1.0
    b_v = np.zeros((2 * n + 1, 1))
    b_v[:n] = b
    b_v[n:2 * n] = b
    c_cl = np.zeros((1, 2 * n + 1))
    c_cl[0, :n] = c
    # the voltage u itself as an output
    c_u = np.zeros((1, 2 * n + 1))
    c_u[0, :n] = ux
    c_u[0, n:2 * n] = ue
    c_u[0, 2 * n] = -g.ki
    return big_a, b_r, b_v, c_cl, c_u


class LqgCompensator:
    """Per-sample compensator of eq. 7.22 on preallocated buffers (see module docstring)."""

    def __init__(self, gains: LqgGains):
        self.gains = gains
        m = gains.model
        self._a = np.ascontiguousarray(m.a)
        self._b = np.ascontiguousarray(m.b.ravel())
        self._c = np.ascontiguousarray(m.c.ravel())
        self._kx = np.ascontiguousarray(gains.kx)
        self._m = np.ascontiguousarray(gains.m_gain if gains.current_estimator else np.zeros(m.order))
        self._l = np.ascontiguousarray(gains.l_gain)
        self._ki = float(gains.ki)
        self._kr = float(gains.kr)
        self._current = gains.current_estimator
        n = m.order
        self._xe = np.zeros(n)      # x_e(k), predicted
        self._xf = np.zeros(n)      # x_e(k|k), filtered
        self._tmp = np.zeros(n)
        self.integral_um = 0.0
        self.last_innovation_um = 0.0

    def reset(self) -> None:
        self._xe[:] = 0.0
        self._xf[:] = 0.0
        self.integral_um = 0.0
        self.last_innovation_um = 0.0

    @property
    def state_estimate(self) -> np.ndarray:
        return self._xf.copy()

    def predicted_output_um(self) -> float:
        return float(self._c @ self._xe)

    @property
    def predicted_state(self) -> np.ndarray:
        """x_e(k+1|k) after the last time update (a view: the command horizon starts from it)."""
        return self._xe

    def correct_applied(self, delta_v: float) -> None:
        """The last time update used u, the actuators got u + ``delta_v``: x_e(k+1|k) += B delta (eq. 7.19
        is linear in u)."""
        self._xe += self._b * delta_v

    def control_v(self, measurement_um: float, reference_ff_um: float) -> float:
        """Measurement update with y(k) and the LQG voltage -K_x x_e(k|k) - K_i i(k) + K_r r(k).

        ``measurement_um`` NaN = dropout: no measurement update (prediction only).
        """
        xe, xf = self._xe, self._xf
        if measurement_um == measurement_um:           # not NaN
            innov = measurement_um - float(self._c @ xe)
            self.last_innovation_um = innov
            if self._current:
                np.multiply(self._m, innov, out=xf)
                xf += xe
            else:
                xf[:] = xe
        else:
            xf[:] = xe
            innov = math.nan
        return -float(self._kx @ xf) - self._ki * self.integral_um + self._kr * reference_ff_um

    def update(self, applied_v: float, measurement_um: float, reference_um: float, integrate: bool = True) -> None:
        """Time update with the voltage actually applied, and the integrator (eq. 7.8)."""
        xe, xf, tmp = self._xe, self._xf, self._tmp
        if self._current:
            np.dot(self._a, xf, out=tmp)
        else:
            np.dot(self._a, xe, out=tmp)
            if measurement_um == measurement_um:
                tmp += self._l * (measurement_um - float(self._c @ xe))
        np.multiply(self._b, applied_v, out=xe)
        xe += tmp
        if integrate and measurement_um == measurement_um and self.gains.integral:
            self.integral_um += reference_um - measurement_um

    def step(self, measurement_um: float, reference_um: float) -> float:
        """One sample of eq. 7.22 without limits: returns u(k) and advances the state."""
        u = self.control_v(measurement_um, reference_um)
        self.update(u, measurement_um, reference_um)
        return u
