"""Stream supervision: sample order and gaps, invalid samples, the watchdog, the re-arm count, the index.

``StreamSupervisor`` judges the sample stream and keeps its counters; it never computes a
voltage.  The controller asks it, per sample, whether the sample is stale, whether a gap or a run
of invalid samples is a fault, and whether the encoder index went by; in a fault, whether the
stream has proved itself for a re-arm.  The choices (docs/controller/safety.md):

* Invalid samples (NaN/inf probes or speed, an encoder count out of range) are dropouts;
  ``watchdog_periods`` consecutive ones, a gap of that many sample indices, or no sample for that
  long (or for the command horizon if longer: the driver applies it meanwhile) -> fault.
* Index acquisition (section 7.5.3): the absolute angle is trusted only after this controller has
  itself seen the index go by - ``index_seen`` turning true after a false one, or an encoder wrap
  between two valid samples that both had ``index_seen``.
* Re-arm: ``rearm_after_samples`` consecutive valid samples, each index one more than the
  previous, and no watchdog stall meanwhile; anything else restarts the count.
"""
from __future__ import annotations

import math

from .controller_config import ControllerConfig
from .controller_io import Sample

__all__ = ["StreamSupervisor"]


class StreamSupervisor:
    """Judges the sample stream (see module docstring); the counters go into the status."""

    def __init__(self, config: ControllerConfig):
        self.config = config
        self._ts = config.control_period_s
        self.samples_processed = 0
        self.watchdog_trips = 0
        self.dropouts = 0
        self.rearms = 0
        self._consecutive_dropouts = 0
        self.fault_reason = ""
        self.last_fault_reason = ""
        self._rearmable = False
        self._good_in_fault = 0          # consecutive good samples since the fault
        self.last_index: int | None = None
        self.last_time_s: float | None = None
        self._last_count = -1
        self._prev_idx: bool | None = None   # driver's index_seen on the previous valid sample (None: none yet)
        self.index_seen = False              # the index was acquired: the absolute angle is known
        self.index_acquired_sample = -1

    # ------------------------------------------------------------------ order and gaps
    @staticmethod
    def index_of(sample_index) -> int | None:
        try:
            return int(sample_index)
        except (TypeError, ValueError, OverflowError):
            return None

    def is_stale(self, k: int | None) -> bool:
        """Not newer than the last sample (a duplicate or late one)."""
        return k is not None and self.last_index is not None and k <= self.last_index

    def admit(self, k: int | None) -> str | None:
        """Count a new sample; a gap below ``watchdog_periods`` indices is dropouts, a longer one a
        fault (its reason is returned)."""
        if k is not None and self.last_index is not None:
            gap = k - self.last_index - 1
            if gap >= self.config.watchdog_periods:
                self.watchdog_trips += 1
                self.last_index = k                         # the re-arm counts in-order samples from here
                return f"watchdog: {gap} samples missing before sample {k}"
            if gap > 0:
                self.dropouts += gap
        if k is not None:
            self.last_index = k
        self.samples_processed += 1
        return None

    def restart(self) -> None:
        """Forget the stream's order and time (after a long pause: identification, reset)."""
        self.last_index = None
        self.last_time_s = None

    # ------------------------------------------------------------------ validity
    def valid(self, s: Sample) -> bool:
        """Finite probes, 0 < rpm < 20000, encoder count in 0..counts_per_rev-1."""
        try:
            a, b, rpm_f, cnt = float(s.eddy_a_um), float(s.eddy_b_um), float(s.speed_rpm), int(s.encoder_count)
        except (TypeError, ValueError, OverflowError):
            return False
        return (math.isfinite(a) and math.isfinite(b) and math.isfinite(rpm_f) and 0 < rpm_f < 20000
                and 0 <= cnt < self.config.counts_per_rev)

    def dropout(self) -> str | None:
        """An invalid sample; the fault reason when it ends a run of ``watchdog_periods``."""
        self.dropouts += 1
        self._consecutive_dropouts += 1
        if self._consecutive_dropouts >= self.config.watchdog_periods:
            self.watchdog_trips += 1
            return f"{self._consecutive_dropouts} consecutive invalid samples (NaN/inf or out of range)"
        return None

    def good(self) -> None:
        self._consecutive_dropouts = 0

    # ------------------------------------------------------------------ index acquisition
    def track_index(self, index_seen: bool, count: int, k: int | None) -> tuple[bool, bool]:
        """A valid sample's index flag and count: (revolution boundary, absolute angle lost)."""
        crossed = index_seen and self._prev_idx is not None and (not self._prev_idx or count < self._last_count)
        lost = False
        if crossed:
            if not self.index_seen:
                self.index_seen = True
                self.index_acquired_sample = k if k is not None else -1
        elif not index_seen and self.index_seen:
            self.forget_index()           # the encoder lost its absolute position (driver restart)
            lost = True
        self._prev_idx = index_seen
        self._last_count = count
        return crossed, lost

    def forget_index(self) -> None:
        self.index_seen = False
        self.index_acquired_sample = -1
        self._prev_idx = None
        self._last_count = -1

    # ------------------------------------------------------------------ watchdog, fault, re-arm
    def stalled(self, now_s: float) -> bool:
        """No sample for more than ``stall_periods`` periods (``watchdog_periods`` or the horizon)."""
        limit = self.config.stall_periods * self._ts
        return self.last_time_s is not None and now_s - self.last_time_s > limit + 1e-9

    def trip(self, reason: str, rearmable: bool) -> None:
        """Enter a fault.  ``rearmable``: an input (stream) fault, left by the re-arm policy."""
        self.fault_reason = reason
        self.last_fault_reason = reason
        self._rearmable = rearmable
        self._good_in_fault = 0

    def latch(self) -> None:
        """A non-stream fault on top of a stream fault: no re-arm."""
        self._rearmable = False

    def restart_rearm_count(self) -> None:
        self._good_in_fault = 0

    def fault_sample(self, k: int | None, valid: bool) -> bool:
        """A sample in fault; True when it completes the re-arm count."""
        self.samples_processed += 1
        need = self.config.rearm_after_samples
        rearm = False
        if self._rearmable and need > 0:
            in_order = k is not None and (self.last_index is None or k == self.last_index + 1)
            self._good_in_fault = self._good_in_fault + 1 if (valid and in_order) else 0
            if self._good_in_fault >= need:
                self.rearms += 1
                rearm = True
        if k is not None:
            self.last_index = k if self.last_index is None else max(k, self.last_index)
        return rearm

    def clear_fault(self) -> None:
        """Leave the fault: the index must be re-acquired."""
        self.fault_reason = ""
        self._rearmable = False
        self._good_in_fault = 0
        self._consecutive_dropouts = 0
        self.forget_index()
