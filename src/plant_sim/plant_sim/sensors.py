"""Measurement chain: two eddy-current probes 45 deg from the actuator axes, and the spindle encoder.

Eddy-current probes (section 6.1, eq. 6.1).  Actuator frame: x_a = horizontal (A-C axis, positive
along the chapter-3 x axis), y_a = vertical (B-D axis, positive up).  The probes a, b measure
x_s, y_s in a frame rotated by phi = 45 deg, and the controller recovers the actuator frame with
eq. 6.1:  [x_a, y_a]^T = R(phi) [x_s, y_s]^T,  R(phi) = [[cos, -sin], [sin, cos]].
So the probes read [x_s, y_s] = R(phi)^T [x_a, y_a]; a pure vertical motion v reads v/sqrt(2)
on both probes.  Each probe adds, in this order: drift, white noise, quantisation.
* Quantisation 0.1 um: "resolution (up to 0.1 um)" (section 6.1).
* White noise: std 0.05 um (assumption, half a quantum; the thesis gives no noise figure).
* Drift: "could drift by +-2 um within a minute of clearing the offset" (section 8.4).  Modelled
  as an independent random walk per probe with diffusion 1 um / sqrt(60 s) (1 sigma = 1 um after
  a minute; assumption) reflected at +-2 um, so it never leaves the band; ``clear_offset`` zeroes it.
* Readings within the period (``measure_within``, probe oversampling): the same chain with the
  period's drift (it walks once per period, in ``measure``) and the same noise std, drawn from a
  stream of its own so that the period-end readings do not depend on whether they are taken.

Encoder (section 7.5.3): 2000 counts per revolution and one index pulse per revolution at the
spindle's zero angle.  It powers up at an unknown angle and counts from 0 there; until the first
index pulse the count is relative (``index_seen`` False), after it the count is absolute:
count = floor(theta / 2 pi * 2000) mod 2000.  ``revolution`` = number of index pulses seen.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planer_tools.frames import actuator_to_sensor_um, sensor_to_actuator_um  # noqa: F401
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, SENSOR_ANGLE_RAD, TWO_PI

from .spindle_dynamics import _require

__all__ = ["SensorConfig", "EddyCurrentSensors", "SpindleEncoder", "actuator_to_sensor_um",
           "sensor_to_actuator_um"]



# eq. 6.1 lives with the topic contract (planer_tools.frames); re-exported here for the plant.


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class SensorConfig:
    angle_rad: float = SENSOR_ANGLE_RAD        # section 6.1: probes 45 deg from the actuators
    resolution_um: float = 0.1                 # section 6.1
    noise_std_um: float = 0.05                 # assumption
    drift_bound_um: float = 2.0                # section 8.4
    drift_um_per_sqrt_s: float = 1.0 / math.sqrt(60.0)  # assumption: 1 um (1 sigma) per minute
    encoder_counts_per_rev: int = ENCODER_COUNTS_PER_REV   # section 7.5.3

    def __post_init__(self):
        w = "SensorConfig"
        _require(_num(self.angle_rad), w, "angle_rad", self.angle_rad, "a finite angle (thesis: pi/4)")
        _require(_num(self.resolution_um) and self.resolution_um >= 0, w, "resolution_um", self.resolution_um,
                 ">= 0 um (0 = no quantisation; thesis 0.1 um)")
        _require(_num(self.noise_std_um) and self.noise_std_um >= 0, w, "noise_std_um", self.noise_std_um, ">= 0 um")
        _require(_num(self.drift_bound_um) and self.drift_bound_um >= 0, w, "drift_bound_um", self.drift_bound_um,
                 ">= 0 um (thesis: 2 um)")
        _require(_num(self.drift_um_per_sqrt_s) and self.drift_um_per_sqrt_s >= 0, w, "drift_um_per_sqrt_s",
                 self.drift_um_per_sqrt_s, ">= 0")
        n = self.encoder_counts_per_rev
        _require(isinstance(n, int) and not isinstance(n, bool) and n >= 4, w, "encoder_counts_per_rev", n,
                 "an integer >= 4 (thesis: 2000)")


class _Normals:
    """Standard normals drawn in blocks from one Generator (deterministic for a seed)."""

    def __init__(self, rng: np.random.Generator, block: int = 8192):
        self._rng, self._block = rng, block
        self._buf: list = []
        self._i = 0

    def take2(self):
        i = self._i
        if i + 2 > len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            i = 0
        self._i = i + 2
        return self._buf[i], self._buf[i + 1]


class _NormalRows:
    """(n, 2) rows of normals with std ``std`` from one Generator, drawn lazily in large blocks."""

    def __init__(self, rng: np.random.Generator, std: float, block_rows: int = 8192):
        self._rng, self._std, self._rows = rng, std, block_rows
        self._buf = np.zeros((0, 2))
        self._i = 0

    def take(self, n: int) -> np.ndarray:
        i = self._i
        if i + n > self._buf.shape[0]:
            self._buf = self._std * self._rng.standard_normal((max(self._rows, n), 2))
            i = 0
        self._i = i + n
        return self._buf[i:i + n]


_WITHIN_STREAM = 1   # SeedSequence([drift seed, 1]): the sub-sample noise, apart from the drift's stream


class EddyCurrentSensors:
    """Probe pair a, b: frame rotation (eq. 6.1), drift, noise and 0.1 um quantisation."""

    def __init__(self, config: SensorConfig, sample_period_s: float, rng: np.random.Generator):
        self.config = config
        self._c, self._s = math.cos(config.angle_rad), math.sin(config.angle_rad)
        self._q = config.resolution_um
        self._noise_std = config.noise_std_um
        self._drift_step = config.drift_um_per_sqrt_s * math.sqrt(sample_period_s)
        self._bound = config.drift_bound_um
        self._noise = _Normals(rng)
        drift_seed = int(rng.integers(2**63))
        self._drift_rng = _Normals(np.random.default_rng(drift_seed))
        self._within_noise = _NormalRows(np.random.default_rng(np.random.SeedSequence([drift_seed, _WITHIN_STREAM])),
                                         self._noise_std)
        # [x_s, y_s] = [h, v] @ rot: x_s = c h + s v, y_s = -s h + c v (eq. 6.1 inverted, as ``measure``)
        self._rot = np.array([[self._c, -self._s], [self._s, self._c]])
        self.drift_a_um = 0.0
        self.drift_b_um = 0.0

    def clear_offset(self) -> None:
        """Zero the probe offsets ("clearing the offset", section 8.4)."""
        self.drift_a_um = self.drift_b_um = 0.0

    def _walk(self, d: float, n: float) -> float:
        d += self._drift_step * n
        b = self._bound
        if d > b:
            d = 2 * b - d
        elif d < -b:
            d = -2 * b - d
        return min(b, max(-b, d))

    def measure(self, horizontal_um: float, vertical_um: float):
        """Probe readings (a, b) [um] of a true (horizontal, vertical) front-bearing displacement."""
        c, s = self._c, self._s
        xs = c * horizontal_um + s * vertical_um
        ys = -s * horizontal_um + c * vertical_um
        if self._drift_step > 0:
            na, nb = self._drift_rng.take2()
            self.drift_a_um = self._walk(self.drift_a_um, na)
            self.drift_b_um = self._walk(self.drift_b_um, nb)
        xs += self.drift_a_um
        ys += self.drift_b_um
        if self._noise_std > 0:
            na, nb = self._noise.take2()
            xs += self._noise_std * na
            ys += self._noise_std * nb
        q = self._q
        if q > 0:
            xs = q * round(xs / q)
            ys = q * round(ys / q)
        return xs, ys

    def measure_within(self, true_um: np.ndarray, out: np.ndarray) -> None:
        """Readings (a, b) [um] of n true (horizontal, vertical) displacements within the current
        period: ``true_um`` (n, 2) in, ``out`` (n, 2) filled.

        Call after ``measure`` of the period: the drift is that period's (no walk here); the noise
        has the same std but comes from the sub-sample stream, not from the readings' one.
        """
        np.matmul(true_um, self._rot, out=out)
        out += (self.drift_a_um, self.drift_b_um)
        if self._noise_std > 0:
            out += self._within_noise.take(out.shape[0])
        q = self._q
        if q > 0:
            np.divide(out, q, out=out)
            np.rint(out, out=out)                 # half to even, as round() in measure
            out *= q


class SpindleEncoder:
    """2000-count incremental encoder with an index pulse at spindle angle 0 (section 7.5.3)."""

    def __init__(self, counts_per_rev: int, power_on_angle_rad: float):
        self.counts_per_rev = counts_per_rev
        self._scale = counts_per_rev / TWO_PI
        self._offset_rad = float(power_on_angle_rad) % TWO_PI
        self.index_seen = False
        self.revolution = 0
        self.count = 0

    def update(self, revolutions_total: int, angle_rad: float) -> None:
        """New true position: ``revolutions_total`` index crossings since power-on, angle in [0, 2 pi)."""
        n = self.counts_per_rev
        if revolutions_total > 0:
            self.index_seen = True
            self.revolution = revolutions_total
            self.count = int(angle_rad * self._scale) % n
        else:
            self.count = int(math.floor((angle_rad - self._offset_rad) * self._scale)) % n

    @property
    def angle_rad(self) -> float:
        """Absolute angle from the count, NaN until the first index pulse."""
        return self.count / self._scale if self.index_seen else math.nan
