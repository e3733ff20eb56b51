"""Reference scheduling: which run-out reference is in use, when it switches, and its target.

* A new reference is validated (``RunoutReference.validate``: knife count, finite values, reach)
  and queued; it is switched in at the next revolution boundary (encoder wrap after the index),
  never mid-revolution.  A refused one leaves the last good reference in use.
* The reference in use is placed within the actuators' two-sided reach (common offset, then
  clipping: ``reference.place_within_reach``) as a ``ReferenceProfile`` r(theta) (eq. 7.1-7.6,
  divided by the cutterhead ratio 1.26).
* With harmonic learning the target is band-limited (``BandLimitedTarget``); at each boundary it
  is re-placed so that the continuous output passes through each knife's target at the knife's
  real instant between the samples (inter-sample kernel), including the imbalance's smooth
  vibration, which the hold does not shape.  See docs/controller/inter-sample.md.
* Knife-point trim (``KnifePointTrim``), with probe readings within the period: what the linear
  models do not predict at the knife instants (hysteresis harmonics above the learned ones, model
  error of the inter-sample kernel) is measured where it matters.  Every revolution the probe value
  at each knife's lowest point is interpolated between the readings that bracket it; its error
  against the knife's target, less its mean over the knives (the common level is the integrator's),
  is collected over batches of ``TRIM_BATCH_REVS`` revolutions, from 3 / ``learning_gain``
  revolutions after the target was built or last trimmed (the learning's settling: 4 % left).
  When a batch is steady (its mean agrees with the previous batch's on every knife within
  ``TRIM_SIGNIFICANCE`` combined standard errors: no transient still settling), each knife whose
  mean differs from zero by more than ``TRIM_SIGNIFICANCE`` standard errors (from the batch's own
  scatter: probe noise and quantisation) with the same sign in both batches has ``knife_trim_gain``
  of their mean added to its constraint in the target; the others are left alone, so a plant the
  models describe keeps its target and noise is not chased.  The constraint-to-knife gain is about 1
  (the learning follows the target).
* Without the index (section 7.5.3) there is no reference: it waits until the index is acquired.

The schedule returns targets (harmonic phasors); the control law uses them.
"""
from __future__ import annotations

import math

import numpy as np
from planer_tools.machine_facts import TWO_PI

from .controller_config import ControllerConfig
from .design import SpeedDesign
from .reference import BandLimitedTarget, ReachPlacement, ReferenceError, ReferenceProfile, RunoutReference

__all__ = ["ReferenceSchedule", "KnifePointTrim"]

TRIM_BATCH_REVS = 10        # revolutions per knife-point trim step
TRIM_SIGNIFICANCE = 3.0     # batch mean / its standard error needed for a step
TRIM_AGREEMENT = 0.25       # steady: two batch means may differ by this fraction of their size (and noise)


class KnifePointTrim:
    """Knife-constraint trims from the probe values at the knives' lowest points (module docstring)."""

    def __init__(self, knife_angles_rad, targets_um, gain: float, settle_revs: int = 0):
        self.angles_rad = np.mod(np.asarray(knife_angles_rad, dtype=float), TWO_PI)
        self.targets_um = np.asarray(targets_um, dtype=float)
        self.gain = float(gain)
        self.trim_um = np.zeros(self.angles_rad.size)
        self._sum = np.zeros(self.angles_rad.size)
        self._count = np.zeros(self.angles_rad.size)
        self._prev = None                    # the last reading of the last period (one period before)
        self._batch = []                     # per revolution: knife errors less their mean
        self._last = None                    # (mean, standard error) of the last batch since a step
        self.settle_revs = int(settle_revs)  # revolutions left out after the start and after each step
        self._wait = self.settle_revs

    def observe(self, theta_rad: float, omega_rad_s: float, period_s: float, y_sub: np.ndarray | None) -> None:
        """The readings y_sub at M equal steps of the period that ends at angle ``theta_rad`` (None:
        not read, the bracket is broken)."""
        if y_sub is None or not omega_rad_s > 0:
            self._prev = None
            return
        m = y_sub.size
        ang = theta_rad - omega_rad_s * period_s * (m - 1 - np.arange(m)) / m
        if self._prev is not None:          # at theta - omega Ts (unwrapped across the index)
            ang, vals = np.r_[theta_rad - omega_rad_s * period_s, ang], np.r_[self._prev, y_sub]
        else:
            vals = y_sub
        self._prev = float(y_sub[-1])
        rel = np.mod(self.angles_rad - ang[0], TWO_PI)
        inside = rel <= ang[-1] - ang[0]
        if np.any(inside):
            self._sum[inside] += self.targets_um[inside] - np.interp(rel[inside], ang - ang[0], vals)
            self._count[inside] += 1

    def update(self) -> bool:
        """At a boundary: close this revolution (every knife seen, else it is dropped); after
        ``TRIM_BATCH_REVS`` of them, a step on the knives whose error is significant.  True if the
        trim moved."""
        seen = bool(np.all(self._count > 0))
        if seen and self._wait > 0:
            self._wait -= 1
        elif seen:
            e = self._sum / self._count
            self._batch.append(e - e.mean())
        self._sum[:] = 0.0
        self._count[:] = 0.0
        if len(self._batch) < TRIM_BATCH_REVS:
            return False
        b = np.array(self._batch)
        self._batch = []
        mean = b.mean(axis=0)
        se = b.std(axis=0, ddof=1) / math.sqrt(b.shape[0])
        last, self._last = self._last, (mean, se)
        # steady: this batch agrees with the one before on every knife (a transient still settling,
        # the learning's after a new target or trim, moves the mean from batch to batch): within
        # TRIM_SIGNIFICANCE standard errors of the quieter batch, plus TRIM_AGREEMENT of the error's
        # size.  The quieter batch's: a large error scattering from revolution to revolution while it
        # settles (a start-up under load) has a large standard error, and agreeing within it says nothing.
        if last is None:
            return False
        drift = np.abs(mean - last[0])
        allowed = TRIM_SIGNIFICANCE * math.sqrt(2.0) * np.minimum(se, last[1]) \
            + TRIM_AGREEMENT * 0.5 * np.abs(mean + last[0])
        if np.any(drift > allowed):
            return False
        # confirmed: beyond TRIM_SIGNIFICANCE standard errors, with the same sign, in both batches
        both = (np.abs(mean) > TRIM_SIGNIFICANCE * se) & (np.abs(last[0]) > TRIM_SIGNIFICANCE * last[1]) \
            & (np.sign(mean) == np.sign(last[0]))
        step = np.where(both, self.gain * 0.5 * (mean + last[0]), 0.0)
        if not np.any(step):
            return False
        self._last = None                      # the step starts a new transient: let it settle
        self._wait = self.settle_revs
        self.trim_um += step - step.mean()
        return True


class ReferenceSchedule:
    """The reference in use, the one waiting for a boundary, and the target they give."""

    def __init__(self, config: ControllerConfig):
        self.config = config
        self._ts = config.control_period_s
        self.reference: RunoutReference | None = None     # in use
        self.pending: RunoutReference | None = None       # switched in at the next boundary
        self.profile: ReferenceProfile | None = None
        self._solver: BandLimitedTarget | None = None
        self._knife_taus = None
        self._target_d1 = 0j
        self.trim: KnifePointTrim | None = None
        self.rejected = 0
        self.last_rejection = ""

    # ------------------------------------------------------------------ queueing
    def submit(self, reference: RunoutReference, rpm: float | None, reach_um: float) -> None:
        """Validate and queue (raises ``ReferenceError`` with ``.reason``, counted)."""
        cfg = self.config
        try:
            if not isinstance(reference, RunoutReference):
                raise ReferenceError(f"expected a RunoutReference, got {type(reference).__name__}")
            reference.validate(cfg.knife_count, cfg.counts_per_rev, rpm, reach_um, cfg.cutterhead_ratio,
                               cfg.max_clipped_fraction)
        except ReferenceError as err:
            self.refuse(err.reason)
            raise
        self.last_rejection = ""
        self.pending = reference

    def refuse(self, reason: str) -> None:
        self.rejected += 1
        self.last_rejection = f"reference refused: {reason}"

    def clear(self) -> None:
        """A zero reference from the next boundary."""
        cfg = self.config
        self.pending = RunoutReference((0.0,) * cfg.knife_count,
                                       tuple(int(i * cfg.counts_per_rev / cfg.knife_count)
                                             for i in range(cfg.knife_count)), 0, "rectangular", 0.5, 0, 0,
                                       (self.reference.revision if self.reference else 0))

    def switch_pending(self) -> bool:
        """At a boundary: take the pending reference into use; True if one was switched in."""
        if self.pending is None:
            return False
        self.reference, self.pending = self.pending, None
        return True

    def forget(self) -> bool:
        """The angle is lost: the reference in use waits for the next index; True if one was in use."""
        if self.pending is None:
            self.pending = self.reference
        if self.reference is None:
            return False
        self.reference = None
        return True

    @property
    def placement(self) -> ReachPlacement | None:
        return self.profile.placement if self.profile is not None else None

    # ------------------------------------------------------------------ target
    def rebuild(self, speed: SpeedDesign | None, harmonics: int, reach_um: float) -> np.ndarray:
        """Profile and target of the reference in use at this speed: phasors [mean, h = 1..H]."""
        self._solver = None
        self._knife_taus = None
        self.trim = None
        if self.reference is None or speed is None:
            self.profile = None
            return np.zeros(harmonics + 1, dtype=complex)
        cfg = self.config
        self.profile = ReferenceProfile(self.reference, speed.rpm, cfg.counts_per_rev, cfg.cutterhead_ratio,
                                        reach_um=reach_um)
        if harmonics > 0:
            self._solver = BandLimitedTarget(self.profile, harmonics)
            self._knife_phasor1 = np.exp(1j * self.profile.knife_angles_rad)
            if cfg.learning and cfg.knife_trim_gain > 0:
                self.trim = KnifePointTrim(self.profile.knife_angles_rad, self.profile.front_bearing_um,
                                           cfg.knife_trim_gain, math.ceil(3.0 / cfg.learning_gain))
            return self._solver.solve()
        return np.array([np.mean(self.profile.table_um)], dtype=complex)

    def retarget(self, theta: float, speed: SpeedDesign | None, d1: complex) -> np.ndarray | None:
        """At a boundary: the target with the knife constraints where the knives really are relative
        to the sampling instants, if that (or the imbalance phasor ``d1``) changed; else None."""
        solver = self._solver
        if solver is None or speed is None or speed.kernel is None:
            return None
        ts = self._ts
        dt = np.mod(self.profile.knife_angles_rad - theta, TWO_PI) / speed.omega_rad_s
        taus = dt - np.floor(dt / ts) * ts
        moved = self._knife_taus is None or np.max(np.abs(taus - self._knife_taus)) >= 2e-6
        trimmed = self.trim is not None and self.trim.update()
        if not moved and not trimmed and abs(d1 - self._target_d1) <= 0.01 * abs(d1) + 0.002:
            return None                              # nothing moved: keep the target (cheap path)
        if moved:                                    # the knives moved relative to the samples: refactor
            self._knife_taus = taus
            self._kernel_now = speed.kernel_rows(taus)
            self._prepared = solver.prepare(self._kernel_now)
        self._target_d1 = d1
        kern = self._kernel_now
        # the imbalance's smooth vibration D is not shaped by the hold: y(C) = sum Re(S K) + Re(D e^{i th}(1 - K_1))
        shift = np.real(d1 * self._knife_phasor1 * (kern[:, 0] - 1.0))
        if self.trim is not None:
            shift = shift + self.trim.trim_um
        return solver.solve(rhs_shift_um=shift, prepared=self._prepared)
