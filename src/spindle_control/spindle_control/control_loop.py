"""``ControlLoop``: what the controller node does around each sample, without ROS.

The node's shell hands every batch of samples it takes to ``handle`` and publishes the answer it returns.
Armed (lifecycle active): the samples go through the core in arrival order, only the newest is answered
(catch-up: the estimator takes the older ones, section "Real time" of controller.py); before each one the
prepared live changes are installed and the identification job is stepped, a sample naming another
commander holds the core in a fault, and the driver's applied-voltage report is judged
(``applied_reports``) before it may replace the voltage meant.  Not armed: the newest sample is answered with
``ramp_to_zero`` from the last voltage (0 V through the slew limit), and a finished fit is still handed to
the core, which drops it.  ``disarm`` holds the core in a fault so that ``arm`` restarts it as a re-arm does.

Events for the shell (``on_event(name)``): 'applied' (the applied reports stopped or started following the
answered samples), 'fault' (the core entered a fault: report it at once, once per fault) and 'publishers'
(the first armed sample while the plant clock knows no sample publisher: look them up now).  The fit runs
in a worker thread while the plant clock's wall watchdog is on (real time), in the callback otherwise.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from .applied_reports import AppliedReportMonitor
from .controller import Command, Mode, Sample, SpindleController
from .controller_report import ControllerReport, NodeView
from .identification_job import IdentificationJob, Phase
from .live_change import LiveChangeQueue
from .output_limit import ramp_to_zero
from .plant_clock import PlantClock

__all__ = ["ControlLoop", "Incoming"]


@dataclass(frozen=True, slots=True)
class Incoming:
    """One SpindleSample as the loop needs it: the core's ``Sample`` (its ``applied_u_v`` as the driver
    reports it, (V_D - V_B) / 2) and the rest of the driver's report on the period it closes."""

    sample: Sample
    applied_command_index: int
    applied_source: int
    commander: str                   # whom the driver obeys ('' : not said)


class ControlLoop:
    """One node's loop (module docstring).

    Parameters
    ----------
    name : str
        The node's fully qualified name (what the driver must obey).
    job : IdentificationJob
        The node's identification job, stepped around each armed sample.
    on_event : callable
        ``on_event(name)`` for 'applied', 'fault' and 'publishers'.
    """

    def __init__(self, name: str, job: IdentificationJob, on_event: Callable[[str], None]):
        self.name, self.job, self._on_event = name, job, on_event
        self.controller: SpindleController | None = None
        self.live: LiveChangeQueue | None = None
        self.clock: PlantClock | None = None
        self.armed = False
        self.idle_u_v = 0.0              # the last voltage answered while not armed (ramped to 0 V)
        self.commands, self.caught_up = 0, 0   # samples answered; taken while behind (no answer)
        self.driver_commander = ""
        self.applied, self._answered = AppliedReportMonitor(), (None, None)
        self.last_sample_s = None        # monotonic time of the newest sample
        self.report = ControllerReport()

    def configure(self, controller: SpindleController, clock: PlantClock) -> None:
        """A new core and its watchdog policy; the applied reports are judged afresh."""
        self.controller, self.live, self.clock = controller, LiveChangeQueue(controller), clock
        self.applied, self._answered = AppliedReportMonitor(), (None, None)

    def release(self) -> None:
        self.controller = self.live = self.clock = None

    def arm(self) -> None:
        """Any fault, latched or held by ``disarm``, cleared: loop from 0 V, index re-acquired."""
        self.controller.reset_fault()
        self.report.rearm()
        self.armed = True

    def disarm(self, why: str) -> None:
        """Stop commanding; a waiting identification is refused, a sweep ends with the core's fault."""
        ctl = self.controller
        if self.armed and ctl is not None:
            self.idle_u_v = float(ctl.status().last_voltage_v)
        self.armed = False
        if ctl is None:
            return
        if self.job.phase is Phase.WAITING:
            self.job.end(f"identification refused: lqg_controller {why}")
        if ctl.mode is not Mode.FAULT:
            ctl.hold_fault(f"lqg_controller {why}")
        self.job.sweep_stopped(ctl)

    def handle(self, batch: list, idle_step_v: float, idle_horizon: int) -> Command:
        """Samples in arrival order; returns the answer to the newest.

        Parameters
        ----------
        batch : list of Incoming
            At least one sample, oldest first.
        idle_step_v, idle_horizon : float, int
            Not armed: the slew step per sample [V] and the horizon length of the 0 V ramp.

        Returns
        -------
        Command
            The answer to ``batch[-1]`` (V_B = -V_D; the horizon in u = V_D).
        """
        newest = batch[-1]
        if self.armed:
            for older in batch[:-1]:
                self._process(older, answer=False)
                self.caught_up += 1
            return self._process(newest, answer=True)
        self.caught_up += len(batch) - 1
        self.driver_commander = newest.commander
        if self.controller is not None:
            self.job.install_fitted(self.controller)   # dropped by the core (not identifying): answered
        self.idle_u_v, horizon = ramp_to_zero(self.idle_u_v, idle_step_v, idle_horizon)
        self.commands += 1
        self.last_sample_s = time.monotonic()
        return Command(newest.sample.sample_index, -self.idle_u_v, self.idle_u_v, False,
                       np.asarray(horizon, dtype=float), newest.sample.speed_rpm)

    def _process(self, s: Incoming, answer: bool) -> Command:
        ctl = self.controller
        self.live.apply_pending()
        self.job.before_sample(ctl, ctl.config.control_period_s)
        if not self.clock.modes and self.clock.follows_plant:
            self._on_event("publishers")
        self.driver_commander = s.commander
        if s.commander and s.commander != self.name:
            ctl.hold_fault(f"not in charge: the driver obeys {s.commander}")
        trusted = self.applied.trusted
        smp = s.sample
        if self.applied.judge(smp.sample_index, s.applied_command_index, s.applied_source, smp.applied_u_v,
                              *self._answered) != trusted:
            self._on_event("applied")
        cmd = ctl.update(replace(smp, stamp_s=time.monotonic(),
                                 applied_u_v=smp.applied_u_v if self.applied.trusted else None), answer)
        if answer:
            self.commands += 1
            self._answered = (smp.sample_index, cmd.voltage_d_v)
        self.last_sample_s = time.monotonic()
        self._fault_news()
        self.job.after_sample(ctl, smp.speed_rpm, threaded=self.clock.wall_watchdog)
        return cmd

    @property
    def watching(self) -> bool:
        """Armed, with the wall-clock watchdog on: the stream's gaps are judged by ``watchdog``."""
        return self.armed and self.clock is not None and self.clock.wall_watchdog

    def watchdog(self, now_s: float) -> bool:
        """The core's watchdog (when ``watching``); True: it tripped or a fault is latched (0 V answered)."""
        if not (self.watching and self.controller.watchdog(now_s)):
            return False
        self._fault_news()
        self.job.sweep_stopped(self.controller)
        return True

    def _fault_news(self) -> None:
        if self.report.fault_news(self.controller.mode):
            self._on_event("fault")

    def judge(self, rivals, samples_problem: str, state_label: str, advance: bool) -> tuple:
        """(level, message, values) for /diagnostics (``ControllerReport``); ``advance``: the 1 Hz report."""
        ctl = self.controller
        since = None if self.last_sample_s is None else time.monotonic() - self.last_sample_s
        rate_checked = self.clock is not None and self.clock.wall_watchdog
        view = NodeView(self.commands, self.caught_up, since, rate_checked,
                        1.0 / ctl.config.control_period_s if ctl is not None else 0.0, tuple(rivals),
                        self.driver_commander, (self.applied.report, samples_problem), self.applied.trusted,
                        self.job.state(ctl))
        if not self.armed:
            return self.report.inactive(state_label, self.idle_u_v, view)
        return self.report.judge(ctl.status(), view, ctl.identification_message, advance)
