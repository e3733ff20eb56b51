"""Identification sweep recording: plays the sweep one sample at a time and records (u, y).

The controller drives the actuators with ``sweep_voltage_v`` through the output limits, records
the voltage applied and the probe reading of each sample (``u[k]`` is applied after ``y[k]`` is
measured; ``correct_last`` puts in what the driver reports it applied),
and, once the sweep is complete, ``identify`` runs N4SID + PEM on the record (about
1 s: off the control loop).  A dropout or a fault during the sweep stops it.
"""
from __future__ import annotations

import numpy as np

from .identification import IdentificationResult, identify
from .plant_model import IdentificationError
from .sweep import SweepConfig, sweep_voltage_v

__all__ = ["SweepRecorder", "NO_SWEEP"]

NO_SWEEP = "no recorded sweep to identify (start_identification first, wait for the end)"


class SweepRecorder:
    """One sweep at a time: ``start``, then ``next_voltage_v``/``record`` per sample, then ``identify``."""

    def __init__(self, sample_period_s: float):
        self._ts = sample_period_s
        self.config: SweepConfig | None = None
        self._sweep: np.ndarray | None = None    # the voltage sequence; None = not running
        self._k = 0
        self._u: list = []
        self._y: list = []
        self._y_sub: list = []                   # per sample the sub-period probe readings (or None)
        self._rpm = 0.0
        self.pending = False                     # recorded, waiting for ``identify``
        self.message = ""                        # how the latest sweep ended ('' while none has ended)

    def start(self, sweep: SweepConfig | None, rpm: float) -> None:
        cfg = sweep if sweep is not None else SweepConfig(sample_period_s=self._ts)
        if abs(cfg.sample_period_s - self._ts) > 1e-12:
            raise IdentificationError(f"sweep sampled at {cfg.sample_period_s} s, controller runs at {self._ts} s")
        self.config = cfg
        self._sweep = sweep_voltage_v(cfg)
        self._k = 0
        self._u, self._y, self._y_sub = [], [], []
        self._rpm = rpm
        self.pending = False
        self.message = ""

    @property
    def recorded(self) -> int:
        """Samples of the sweep recorded so far."""
        return self._k

    @property
    def length(self) -> int:
        """Samples of the running (or last) sweep; 0 before the first."""
        return 0 if self.config is None else self.config.samples

    @property
    def playing(self) -> bool:
        return not self.pending and self._sweep is not None

    def next_voltage_v(self, rpm: float) -> float:
        """The sweep's next voltage (before the output limits); ``rpm``: the speed now."""
        self._rpm = rpm
        return float(self._sweep[self._k])

    def record(self, applied_v: float, y_um: float, y_sub_um=None) -> None:
        """``y_sub_um``: the vertical displacement at equal steps within the period this sample closed
        (probe oversampling, None = not read)."""
        self._u.append(applied_v)
        self._y.append(y_um)
        self._y_sub.append(y_sub_um)
        self._k += 1
        if self._k >= self._sweep.size:
            self.pending = True

    def correct_last(self, applied_v: float) -> None:
        """The driver applied ``applied_v`` for the last recorded sample: record that instead."""
        if self._u:
            self._u[-1] = applied_v

    def upcoming_v(self, n: int) -> np.ndarray:
        """The next ``n`` sweep voltages (before the output limits); 0 V past the sweep's end."""
        out = np.zeros(n)
        if self._sweep is not None and not self.pending:
            part = self._sweep[self._k:self._k + n]
            out[:part.size] = part
        return out

    def stop(self, message: str) -> None:
        """The sweep ends without a result (dropout, fault, abort)."""
        self._sweep = None
        self.pending = False
        self.message = message

    def take(self) -> tuple:
        """The recorded sweep (u, y, y_sub or None, config, spindle_hz); the recorder is then idle."""
        if not self.pending:
            raise IdentificationError(NO_SWEEP)
        u, y = np.array(self._u), np.array(self._y)
        y_sub = _sub_samples(self._y_sub)
        rpm = self._rpm
        self.pending = False
        self._sweep = None
        return u, y, y_sub, self.config, (rpm / 60.0 if rpm > 0 else None)

    def identify(self) -> IdentificationResult:
        """N4SID + PEM on the recorded sweep, order choice (raises ``IdentificationError``)."""
        u, y, y_sub, cfg, spindle_hz = self.take()
        return identify(u, y, cfg, spindle_hz=spindle_hz, y_sub_um=y_sub)


def _sub_samples(rows: list):
    """(N, M) with NaN rows where a sample had none, if at least 90 % have the same M >= 2; else None."""
    sizes = [len(r) for r in rows if r is not None]
    if not sizes:
        return None
    m = max(set(sizes), key=sizes.count)
    if m < 2 or sizes.count(m) < 0.9 * len(rows):
        return None
    out = np.full((len(rows), m), np.nan)
    for i, r in enumerate(rows):
        if r is not None and len(r) == m:
            out[i] = r
    return out
