"""Run-time changes of ``LIVE_PARAMETERS`` (voltage limit, slew limit, learning gain) on a running loop.

``LiveChange`` is one validated change (``SpindleController.prepare_live_change``), installed between two
samples by ``apply_live_change``.  ``LiveChangeQueue`` brings changes submitted from outside the sample path
(the node's parameter callback) to the next sample: a limits change is cheap and prepared at once, the
newest replacing an older one not yet applied (the values merged); a learning_gain change needs the learning
step's stability check (section 7.4, ms to tens of ms), so it is prepared in a short-lived thread and
queued when ready, and no sample waits for it.  Only ``apply_pending`` touches the controller's loop.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

from .controller_config import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError
from .design import SpeedDesign

__all__ = ["LiveChange", "LiveChangeQueue"]


@dataclass(frozen=True)
class LiveChange:
    """A validated run-time change of ``LIVE_PARAMETERS`` (``SpindleController.prepare_live_change``)."""

    changes: dict
    config: ControllerConfig
    speed: SpeedDesign | None     # re-designed learning step (learning_gain changed), computed off the loop
    gain_revision: int            # the design ``speed`` was computed for


class LiveChangeQueue:
    """Changes for one controller, applied at its next sample (``apply_pending``, from the sample path).

    Parameters
    ----------
    controller : SpindleController
        The running core; ``submit`` validates with it, ``apply_pending`` installs into it.
    """

    def __init__(self, controller):
        self._controller = controller
        self._lock = threading.Lock()
        self._limits = {}           # accepted voltage/slew values not yet applied (merged)
        self._ready = []            # prepared LiveChanges, in the order they became ready
        self._threads = []

    def submit(self, **values: float) -> None:
        """Validate now and queue for the next sample.

        Parameters
        ----------
        **values : float
            ``LIVE_PARAMETERS`` names and their new values.

        Raises
        ------
        ControllerConfigError
            A name that is not live, or a value out of range (nothing is queued then).
        """
        values = {k: float(v) for k, v in values.items()}
        for name in values:
            if name not in LIVE_PARAMETERS:
                raise ControllerConfigError(name, values[name], f"one of {LIVE_PARAMETERS} at run time")
        ctl = self._controller
        ctl.check_live_change(**values)
        limits = {k: v for k, v in values.items() if k != "learning_gain"}
        if limits:
            with self._lock:
                self._limits.update(limits)
                change = ctl.prepare_live_change(**self._limits)
                self._ready = [c for c in self._ready if "learning_gain" in c.changes] + [change]
        if "learning_gain" in values:
            worker = threading.Thread(target=self._prepare_learning_gain, args=(values["learning_gain"],),
                                      name="live-learning-gain", daemon=True)
            self._threads = [t for t in self._threads if t.is_alive()] + [worker]
            worker.start()

    def _prepare_learning_gain(self, gain: float) -> None:
        change = self._controller.prepare_live_change(learning_gain=gain)
        with self._lock:
            self._ready.append(change)

    @property
    def pending(self) -> bool:
        """A prepared change waits for the next sample."""
        return bool(self._ready)

    def apply_pending(self) -> int:
        """Between two samples: install every prepared change, oldest first.

        Returns
        -------
        int
            How many changes were installed (0: none ready; the check takes no lock then).
        """
        if not self._ready:
            return 0
        with self._lock:
            changes, self._ready, self._limits = self._ready, [], {}
        for change in changes:
            self._controller.apply_live_change(change)
        return len(changes)

    def join(self, timeout_s: float = 5.0) -> None:
        """Wait for learning-gain preparations still running (tests, shutdown)."""
        for worker in self._threads:
            worker.join(timeout_s)
