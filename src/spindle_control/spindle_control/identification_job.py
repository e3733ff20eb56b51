"""One identification on demand (the Identify action's work), without ROS: request, sweep, fit, re-tune.

The controller node's action server is a thin adapter over ``IdentificationJob``: a goal is a ``request``, the
node's ``ControlLoop`` calls ``before_sample``/``after_sample`` around each ``SpindleController.update``, the
node calls ``watch`` from a timer, and the job reports its phase through ``on_feedback`` and ends exactly once
through ``on_done`` with an ``Outcome``.  Every method is called from the node's one executor thread, except the
fit's worker thread, which only computes and hands its result over (installed at the next sample).

Phases: waiting (accepted; the sweep starts at the next sample), sweep (the controller drives the actuators
and records), fit (N4SID + PEM on the record: in a worker thread in real time, the samples answered with 0 V
meanwhile; in the sample callback in lock-step, where the plant waits), re-tune (the model installed, the
speed design, the knowledge-base entry stored).  ``cancel`` aborts the sweep at once: the controller answers
0 V from the next sample and holds it (idle) until a new identification or deactivate + activate.

Knowledge base (section 7.6): ``configure`` loads it (the node's ``knowledge_base_path``), installs the gains
stored for the cutterhead and speed, and a successful identification's entry is stored and the file
rewritten; a ``store`` given to the constructor takes the entries instead (scenarios, tests).
"""
from __future__ import annotations

import enum
import threading
import time
from dataclasses import dataclass
from typing import Callable

from .controller import Mode, SpindleController
from .knowledge_base import KnowledgeBase, KnowledgeBaseEntry
from .plant_model import IdentificationError
from .sweep import SweepConfig

__all__ = ["IdentificationJob", "Outcome", "Phase", "STALL_S"]

STALL_S = 5.0              # an identification that sees no sample for this long ends as failed
FEEDBACK_EVERY = 100       # sweep samples between two progress reports (10 Hz at 1 kHz)


class Phase(enum.IntEnum):
    """Identify.Feedback.PHASE_* (same numbers)."""
    WAITING = 0
    SWEEP = 1
    FIT = 2
    RETUNE = 3

    @property
    def label(self) -> str:
        return ("waiting", "sweep", "fit", "re-tune")[self.value]


@dataclass(frozen=True)
class Outcome:
    """How one identification ended (Identify.Result); ``canceled``: ended by ``cancel``."""
    success: bool
    message: str
    fit_pct: float = 0.0
    model_order: int = 0
    canceled: bool = False


class IdentificationJob:
    """At most one identification at a time, driven by the sample stream of one ``SpindleController``.

    Parameters
    ----------
    store : callable or None
        ``store(entry)`` keeps a successful identification's ``KnowledgeBaseEntry``; None: the knowledge base
        given to ``configure`` keeps it (and its file is rewritten).
    cutterhead_mass_g : float
        The knowledge-base key [g] (``configure`` sets it again).
    """

    def __init__(self, store: Callable[[KnowledgeBaseEntry], None] | None = None, cutterhead_mass_g: float = 0.0):
        self._store = store
        self.mass_g = float(cutterhead_mass_g)
        self.knowledge: KnowledgeBase | None = None
        self.path = ""
        self._on_done = None           # the running job's callbacks (None: no job)
        self._on_feedback = None
        self._sweep: dict | None = None   # requested sweep settings, taken at the next sample
        self.phase: Phase | None = None
        self._fitting = False          # N4SID + PEM running in the worker thread
        self._fitted = None            # (result, error, rpm) from the worker, installed at the next sample
        self._abort_reason = None      # ends the sweep at the next sample (no samples: stalled)
        self._seen = (0, 0.0)          # (samples handled, when that count last changed) for ``watch``

    def configure(self, ctl: SpindleController, path: str, mass_g: float, rpm: float) -> KnowledgeBaseEntry | None:
        """Load the knowledge base and install the gains stored for this cutterhead near ``rpm``.

        Parameters
        ----------
        ctl : SpindleController
            The controller core just built (its model and gains are set from the entry found).
        path : str
            The YAML file ('' = none: an empty base, nothing written); a missing file is an empty base.
        mass_g, rpm : float
            The cutterhead mass [g] (the key of every entry stored from now on) and the expected speed [rpm].

        Returns
        -------
        KnowledgeBaseEntry or None
            The entry installed, None without one.

        Raises
        ------
        ValueError
            A malformed file (``KnowledgeBaseError``, naming the entry and field) or an entry that does not fit
            the controller (e.g. another control period).
        """
        knowledge = KnowledgeBase.load(path) if path else KnowledgeBase()
        entry = knowledge.lookup(mass_g, rpm)
        if entry is not None:
            ctl.set_model(entry.model, entry.inter_sample, **entry.gains())
            ctl.prepare_speed(rpm)   # the speed design (ms) must not land in sample 1
        self.knowledge, self.path, self.mass_g = knowledge, path, float(mass_g)
        return entry

    def release(self) -> None:
        """Back to unconfigured: no knowledge base (a running job is ended first with ``end``)."""
        self.knowledge, self.path = None, ""

    def _keep(self, entry: KnowledgeBaseEntry) -> None:
        if self._store is not None:
            self._store(entry)
            return
        if self.knowledge is None:
            raise ValueError("no knowledge base to store the entry in (configure the job first)")
        self.knowledge.store(entry)
        if self.path:
            self.knowledge.save(self.path)

    @property
    def busy(self) -> bool:
        return self._on_done is not None

    @property
    def fitting(self) -> bool:
        """The worker is fitting, or its result waits for the next sample."""
        return self._fitting or self._fitted is not None

    def state(self, ctl: SpindleController | None = None) -> str:
        """For diagnostics: 'requested', 'sweeping', 'fitting' or 'none'; with ``ctl``, also an identification
        the controller runs without a job (started on the core directly)."""
        if self.phase is Phase.WAITING:
            return "requested"
        if self.phase is Phase.SWEEP:
            return "sweeping"
        if self.phase is not None or self.fitting:
            return "fitting"
        if ctl is not None and ctl.mode is Mode.IDENTIFYING:
            return "fitting" if ctl.identification_pending else "sweeping"
        return "none"

    # --- the goal
    def request(self, on_done: Callable[[Outcome], None], on_feedback: Callable[[Phase, float, int], None],
                refusal: str | None, amplitude_v: float = 0.0, duration_s: float = 0.0, max_hz: float = 0.0,
                handled: int = 0) -> bool:
        """Accept one identification (the sweep starts at the next sample), or end it at once: ``refusal``
        (the node's reason, e.g. not active), or one already running.  Zero sweep settings are the defaults."""
        if self.busy:
            on_done(Outcome(False, "identification refused: one is already running (cancel it first)"))
            return False
        if refusal:
            on_done(Outcome(False, refusal))
            return False
        self._sweep = {k: v for k, v in (("amplitude_v", amplitude_v), ("duration_s", duration_s),
                                         ("max_hz", max_hz)) if v > 0}
        self._on_done, self._on_feedback = on_done, on_feedback
        self._abort_reason = None
        self._seen = (handled, time.monotonic())
        self._enter(Phase.WAITING, 0.0, 0)
        return True

    def cancel(self, ctl: SpindleController | None) -> bool:
        """Abort now: the sweep stops, 0 V from the next sample, held (idle); the goal ends canceled."""
        if not self.busy:
            return False
        if ctl is not None and ctl.mode is Mode.IDENTIFYING:
            ctl.abort_identification("canceled", hold_zero=True)
        self._sweep = None
        self._end(Outcome(False, "identification canceled: sweep aborted, 0 V held", canceled=True))
        return True

    def end(self, message: str) -> None:
        """The node ends the job (deactivated, shutting down); a sweep is left to the controller's fault."""
        self._sweep = None
        if self.busy:
            self._end(Outcome(False, message))

    def watch(self, handled: int) -> None:
        """From a timer: no sample for ``STALL_S`` ends the job (the sweep ends at the next sample, if any)."""
        if not self.busy:
            return
        now = time.monotonic()
        if handled != self._seen[0] or self.fitting:
            self._seen = (handled, now)
            return
        if now - self._seen[1] <= STALL_S:
            return
        where = f"no sample for {STALL_S:g} s"
        if self.phase is Phase.WAITING:
            self._sweep = None
            self._end(Outcome(False, f"identification not started: {where} (is the plant running?)"))
        else:
            self._abort_reason = where
            self._end(Outcome(False, f"identification aborted: {where}"))

    # --- around each sample (the node's sample callback)
    def before_sample(self, ctl: SpindleController, period_s: float) -> None:
        """Install a finished fit, start a requested sweep, apply a pending abort."""
        self.install_fitted(ctl)
        if self._sweep is not None:
            sweep, self._sweep = self._sweep, None
            try:
                config = SweepConfig(sample_period_s=period_s, **sweep)
            except (IdentificationError, TypeError, ValueError) as exc:
                self._end(Outcome(False, f"identification refused: bad sweep: {exc}"))
                config = None
            try:
                if config is not None:
                    ctl.start_identification(config)
                    self._enter(Phase.SWEEP, 0.0, 0)
            except IdentificationError as exc:
                self._end(Outcome(False, str(exc)))
        if self._abort_reason is not None:
            ctl.abort_identification(self._abort_reason)
            self._abort_reason = None

    def after_sample(self, ctl: SpindleController, rpm: float, threaded: bool) -> None:
        """Progress; the fit once the sweep is recorded (``threaded``: in the worker); a sweep that ended."""
        if ctl.identification_pending and not self._fitting:
            self._fit(ctl, rpm, threaded)
        elif self.phase is Phase.SWEEP:
            if ctl.mode is not Mode.IDENTIFYING:
                self._end(Outcome(False, ctl.identification_message or "identification aborted"))
            elif ctl.sweep.recorded % FEEDBACK_EVERY == 0:
                self._enter(Phase.SWEEP, ctl.sweep.recorded / max(ctl.sweep.length, 1), ctl.sweep.recorded)

    def sweep_stopped(self, ctl: SpindleController) -> None:
        """The controller left the sweep outside a sample (watchdog fault, deactivated): answer now."""
        if self.phase is Phase.SWEEP and ctl.mode is not Mode.IDENTIFYING:
            self._end(Outcome(False, ctl.identification_message or "identification aborted"))

    def install_fitted(self, ctl: SpindleController) -> None:
        """Between two samples: the worker's model (or its failure), if it is ready, goes into the controller."""
        if self._fitted is None:
            return
        result, error, rpm, prepared = self._fitted
        self._fitted = None
        if error is None:
            try:
                ctl.install_identification(result, prepared)
            except (IdentificationError, ValueError) as exc:
                error = exc
        else:
            ctl.fail_identification(error)
        self._ended(ctl, result if error is None else None, error, rpm, retuned=prepared is not None)

    def _fit(self, ctl: SpindleController, rpm: float, threaded: bool) -> None:
        n = ctl.sweep.recorded
        self._enter(Phase.FIT, 1.0, n)
        if not threaded:
            try:
                result = ctl.finish_identification()
            except (IdentificationError, ValueError) as exc:
                self._ended(ctl, None, exc, rpm)
            else:
                self._ended(ctl, result, None, rpm)
            return
        self._fitting = True

        def work():
            # the fit and the gains' design (~0.1-0.2 s of CPU) here, so that the samples keep being answered
            try:
                result = ctl.identify_recorded()
                fitted = (result, None, rpm, ctl.prepare_model(result.model, result.inter_sample, rpm))
            except (IdentificationError, ValueError) as exc:
                fitted = (None, exc, rpm, None)
            self._fitted, self._fitting = fitted, False
        threading.Thread(target=work, name="identification", daemon=True).start()

    def _ended(self, ctl: SpindleController, result, error, rpm: float, retuned: bool = False) -> None:
        """Re-tune (speed design, knowledge base) and the outcome; a job already ended (canceled) is not
        answered twice, but a model that made it into the controller is still stored.  ``retuned``: the
        installed design was prepared off the loop at ``rpm`` (no speed design here)."""
        if error is not None:
            if self.busy:
                self._end(Outcome(False, str(error)))
            return
        self._enter(Phase.RETUNE, 1.0, result.samples)
        try:
            if not (retuned and ctl.law.speed is not None and ctl.law.speed.rpm == rpm):
                ctl.prepare_speed(rpm)
            c = ctl.config
            fit = float(result.fit_pct_by_order[result.order])
            self._keep(KnowledgeBaseEntry(cutterhead_mass_g=self.mass_g, rpm=rpm, model=result.model,
                                           alpha=c.alpha, beta=c.beta, rho=c.rho, gamma=c.gamma, kr=c.kr,
                                           inter_sample=result.inter_sample, model_order=result.order,
                                           fit_pct=fit))
        except (IdentificationError, ValueError, OSError) as exc:
            if self.busy:
                self._end(Outcome(False, f"identification re-tune failed: {exc}"))
            return
        if self.busy:
            self._end(Outcome(True, f"order {result.order}, fit {fit:.1f} % (half-split validation)", fit,
                              int(result.order)))

    def _enter(self, phase: Phase, progress: float, samples: int) -> None:
        self.phase = phase
        if self._on_feedback is not None:
            self._on_feedback(phase, float(progress), int(samples))

    def _end(self, outcome: Outcome) -> None:
        done = self._on_done
        self._on_done = self._on_feedback = None
        self.phase = None
        if done is not None:
            done(outcome)
