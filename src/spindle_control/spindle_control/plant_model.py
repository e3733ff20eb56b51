"""The plant model the controller designs on: x(k+1) = A x + B u + F v, y = C x (eq. 6.4 / 7.18).

Sampled at the control period, u [V] push-pull actuator voltage, y [um] front-bearing vertical
displacement.  Produced by the identification (``identification.identify``) or loaded from the
knowledge base.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ["IdentificationError", "StateSpaceModel", "free_response"]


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
            y = y + free_response(self.a, self.c, len(u_v)) @ np.asarray(x0, dtype=float)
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


def free_response(a: np.ndarray, c: np.ndarray, n: int) -> np.ndarray:
    """Rows C A^k, k = 0..n-1 (response to the initial state)."""
    out = np.empty((n, a.shape[0]))
    row = c.reshape(1, -1).copy()
    for k in range(n):
        out[k] = row
        row = row @ a
    return out
