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
* Without the index (section 7.5.3) there is no reference: it waits until the index is acquired.

The schedule returns targets (harmonic phasors); the control law uses them.
"""
from __future__ import annotations

import math

import numpy as np

from .controller_config import ControllerConfig
from .design import SpeedDesign
from .reference import BandLimitedTarget, ReachPlacement, ReferenceError, ReferenceProfile, RunoutReference

__all__ = ["ReferenceSchedule"]

TWO_PI = 2.0 * math.pi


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
        if self.reference is None or speed is None:
            self.profile = None
            return np.zeros(harmonics + 1, dtype=complex)
        cfg = self.config
        self.profile = ReferenceProfile(self.reference, speed.rpm, cfg.counts_per_rev, cfg.cutterhead_ratio,
                                        reach_um=reach_um)
        if harmonics > 0:
            self._solver = BandLimitedTarget(self.profile, harmonics)
            self._knife_phasor1 = np.exp(1j * self.profile.knife_angles_rad)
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
        if not moved and abs(d1 - self._target_d1) <= 0.01 * abs(d1) + 0.002:
            return None                              # nothing moved: keep the target (cheap path)
        if moved:                                    # the knives moved relative to the samples: refactor
            self._knife_taus = taus
            self._kernel_now = speed.kernel_rows(taus)
            self._prepared = solver.prepare(self._kernel_now)
        self._target_d1 = d1
        kern = self._kernel_now
        # the imbalance's smooth vibration D is not shaped by the hold: y(C) = sum Re(S K) + Re(D e^{i th}(1 - K_1))
        shift = np.real(d1 * self._knife_phasor1 * (kern[:, 0] - 1.0))
        return solver.solve(rhs_shift_um=shift, prepared=self._prepared)
