"""``SpindleController``: the hardware-free controller core, a thin composition of its parts.

The ROS node (``lqg_controller_node.py``) and the in-process scenarios (planer_bringup) wrap this
object; nothing here imports rclpy.  The parts and what is done to them between samples (model, LQG
design, speed design, live changes, reference, feedforward) are ``ControllerDesign``
(controller_design.py); here: the sample path, the modes, identification, safety and the status.
One call per control period, like ros2_control's ``update(time, period)``::

    command = controller.update(Sample(sample_index, encoder_count, index_seen, eddy_a_um, eddy_b_um,
                                       speed_rpm, stamp_s))

Signal chain of one sample (front-bearing frame, vertical axis B-D, + up):

    probes (a, b) --eq. 6.1--> y [um]               encoder count --index--> theta [rad]
    StreamSupervisor   (supervision.py)       gaps, invalid samples, watchdog, re-arm, index
    ReferenceSchedule  (reference_schedule.py) r(theta) within reach, switched at a boundary
    SweepRecorder      (sweep_recorder.py)    the identification sweep, in ``Mode.IDENTIFYING``
    ControlLaw         (control_law.py)       LQG (eq. 7.22b) + learning - feedforward (eq. 7.25)
    OutputLimiter      (output_limit.py)      NaN guard, clamp +-150 V, slew --> u;  V_D = +u, V_B = -u

Modes (``Mode``): IDLE (no model: 0 V), IDENTIFYING (sweep, then 0 V until
``finish_identification``), TRACKING (control on; a zero reference is vibration control), FAULT
(0 V; a stream fault re-arms after ``rearm_after_samples`` good samples, any other is latched
until ``reset_fault``).  On leaving a fault the loop states restart, the output starts from 0 V
through the slew limit and the index must be re-acquired.  The safety choices and their reasons:
docs/controller/safety.md.

Real time (docs/controller/horizon.md): each command carries the next ``horizon_samples``
voltages predicted as if no measurement arrived (``Command.horizon_u_v``; the sweep itself while
identifying, 0 V in the modes without control) and the speed they were computed for
(``Command.speed_rpm``), so a driver whose next command is late applies the prediction.  A
non-finite horizon is never sent: it is an internal error, 0 V and a latched fault.  The voltage
the driver reports it applied (``Sample.applied_u_v``) replaces the one meant in the estimator,
the online estimates and the sweep record.  ``update(s, answer=False)`` is the catch-up path: the
same estimator update, no horizon.  A watchdog call that comes late (this process was not
running) restarts the input's window instead of tripping.
"""
from __future__ import annotations

import math
import time

import numpy as np
from planer_tools.machine_facts import TWO_PI

from .controller_config import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError
from .controller_design import ControllerDesign, PreparedModel
from .controller_io import Command, ControllerStatus, Mode, Sample
from .identification import IdentificationResult, identify
from .inter_sample import InterSampleModel
from .live_change import LiveChange
from .lqg import LqgDesignError
from .plant_model import IdentificationError, StateSpaceModel
from .reference import ReferenceError
from .sweep import SweepConfig
from .sweep_recorder import NO_SWEEP

__all__ = ["SpindleController", "ControllerConfig", "ControllerConfigError", "ControllerStatus", "Command",
           "LiveChange", "LIVE_PARAMETERS", "Mode", "ReferenceError", "Sample"]

_ZERO = (0.0, 0.0, False)          # (V_B, V_D, saturated)


class SpindleController(ControllerDesign):
    """Hardware-free controller core (see module docstring); its design side is ``ControllerDesign``."""

    def __init__(self, config: ControllerConfig | None = None, model: StateSpaceModel | None = None,
                 inter_sample: InterSampleModel | None = None):
        super().__init__(config)
        cfg = self.config
        self._sin_phi, self._cos_phi = math.sin(cfg.sensor_angle_rad), math.cos(cfg.sensor_angle_rad)
        self._count_scale = TWO_PI / cfg.counts_per_rev
        self.tracking_samples = 0
        self.last_identification: IdentificationResult | None = None
        self._mode_before_sweep = Mode.IDLE
        self._last = _ZERO
        self._last_u = None           # the last answer's u, and who made it ('law', 'sweep' or None)
        self._last_source = None
        self._watchdog_call_s = None
        self._zero_horizon = np.zeros(cfg.horizon_samples)
        if model is not None:
            self.set_model(model, inter_sample)

    # ------------------------------------------------------------------ identification
    def start_identification(self, sweep: SweepConfig | None = None) -> None:
        """Begin the sine sweep of section 6.5.3 (the controller drives the actuators)."""
        if self._mode is Mode.FAULT:
            raise IdentificationError(f"identification refused: controller in fault ({self.stream.fault_reason})")
        if self._mode is Mode.IDENTIFYING:
            raise IdentificationError("identification refused: already running")
        self.sweep.start(sweep, self._rpm)
        self._mode_before_sweep = self._mode
        self._mode = Mode.IDENTIFYING

    @property
    def identification_message(self) -> str:
        """How the latest identification ended ('' while none has ended since the last start)."""
        return self.sweep.message

    @property
    def identification_pending(self) -> bool:
        """True when the sweep is recorded and ``finish_identification`` should be called."""
        return self.sweep.pending

    def finish_identification(self) -> IdentificationResult:
        """N4SID + PEM on the recorded sweep, order choice, re-design (may take ~1 s; call off the loop).

        The same in two steps, so that the samples keep being answered (0 V) meanwhile:
        ``identify_recorded`` (the computation; it only reads the record taken from the recorder, so it
        may run in another thread) and ``install_identification`` (between samples)."""
        if not self.sweep.pending:
            raise IdentificationError(NO_SWEEP)
        try:
            res = self.identify_recorded()
        except IdentificationError as err:
            self.fail_identification(err)
            raise
        self.install_identification(res)
        self.stream.restart()      # the computation may have taken many periods: restart the stream checks
        return res

    def identify_recorded(self) -> IdentificationResult:
        """N4SID + PEM + order choice on the recorded sweep; the controller answers 0 V until
        ``install_identification`` (or ``fail_identification``)."""
        u, y, y_sub, cfg, spindle_hz = self.sweep.take()
        return identify(u, y, cfg, spindle_hz=spindle_hz, y_sub_um=y_sub)

    def install_identification(self, res: IdentificationResult, prepared: PreparedModel | None = None) -> None:
        """Re-design on an identified model and track (call between samples); ``prepared``: that design
        already made off the loop (``prepare_model``), so that this call is cheap."""
        if self._mode is not Mode.IDENTIFYING:
            raise IdentificationError(f"identification result dropped: the controller left identification "
                                      f"({self.sweep.message or self._mode})")
        try:
            if prepared is not None:
                self.install_prepared(prepared)
            else:
                self.set_model(res.model, res.inter_sample)
        except (IdentificationError, LqgDesignError) as err:
            self.fail_identification(err)
            raise
        self.last_identification = res
        self._mode = Mode.TRACKING
        self._reset_loop_state()

    def fail_identification(self, err: Exception) -> None:
        """The identification ended without a model: back to the mode before the sweep."""
        if self._mode is Mode.IDENTIFYING:
            prev = self._mode_before_sweep
            self._mode = prev if prev is not Mode.IDENTIFYING else Mode.IDLE
            if self.gains is None:
                self._mode = Mode.IDLE
        self.sweep.message = f"identification failed: {err}"

    def abort_identification(self, reason: str = "aborted", hold_zero: bool = False) -> None:
        """``hold_zero``: 0 V held (idle) afterwards, until a new identification or ``reset_fault``."""
        if self._mode is Mode.IDENTIFYING:
            prev = self._mode_before_sweep
            self._mode = prev if (prev is not Mode.IDENTIFYING and self.gains is not None) else \
                (Mode.TRACKING if self.gains is not None else Mode.IDLE)
            if hold_zero:
                self._mode = Mode.IDLE
            self.sweep.stop(f"identification aborted: {reason}")
            self.limiter.u_prev = 0.0

    # ------------------------------------------------------------------ safety
    def _fault(self, reason: str, rearmable: bool = True) -> tuple:
        """0 V now.  ``rearmable``: an input (stream) fault, left by the re-arm policy; otherwise
        latched until ``reset_fault``."""
        if self._mode is not Mode.FAULT:
            if self._mode is Mode.IDENTIFYING:
                self.sweep.stop(f"identification aborted: {reason}")
            self._mode = Mode.FAULT
            self.stream.trip(reason, rearmable)
        elif not rearmable:
            self.stream.latch()
        self.limiter.u_prev = 0.0
        self._last = _ZERO
        return _ZERO

    def hold_fault(self, reason: str) -> None:
        """An outside condition that makes commanding unsafe while it lasts (the driver obeys another
        commander): 0 V and fault now; every further report restarts the re-arm count."""
        if self._mode is Mode.FAULT:
            self.stream.restart_rearm_count()
            self.stream.fault_reason = reason
        else:
            self._fault(reason)

    def watchdog(self, now_s: float | None = None) -> bool:
        """Call periodically; True when the input has stopped (-> 0 V and fault) or a fault is latched."""
        now = time.monotonic() if now_s is None else float(now_s)
        sup = self.stream
        prev, self._watchdog_call_s = self._watchdog_call_s, now
        window = self.config.stall_periods * self._ts
        if prev is not None and now - prev > window and sup.last_time_s is not None:
            # this call is late: the controller itself did not run, samples may be waiting
            sup.last_time_s = max(sup.last_time_s, now)
            return self._mode is Mode.FAULT
        if self._mode is Mode.FAULT:
            if sup.stalled(now):
                sup.restart_rearm_count()          # stalled again: the re-arm count starts over
            return True
        if sup.stalled(now) and self._mode in (Mode.TRACKING, Mode.IDENTIFYING):
            sup.watchdog_trips += 1
            self._fault(f"watchdog: no sample for {1e3 * (now - sup.last_time_s):.1f} ms "
                        f"(> {self.config.stall_periods} periods)")
            return True
        return False

    def on_timeout(self) -> Command:
        """The node's own timeout path: output 0 V now and latch a fault.  Returns the zero command."""
        if self._mode is not Mode.FAULT:
            self.stream.watchdog_trips += 1
        last = self.stream.last_index
        return Command(last if last is not None else -1, *self._fault("timeout: sample stream stopped (node timeout)"))

    def reset_fault(self) -> None:
        """Leave the fault state (any fault); loop states restart from zero (learning keeps its
        model-based part), the output from 0 V, and the index must be re-acquired before tracking."""
        if self._mode is not Mode.FAULT:
            return
        self._leave_fault()
        self.stream.restart()

    def _leave_fault(self) -> None:
        self.stream.clear_fault()
        self._mode = Mode.TRACKING if self.gains is not None else Mode.IDLE
        self._reset_loop_state()
        self._forget_reference()

    def _reset_loop_state(self) -> None:
        self.law.reset()
        self.limiter.u_prev = 0.0

    # ------------------------------------------------------------------ the sample
    def update(self, sample: Sample, answer: bool = True) -> Command:
        """One control period: the command answering ``sample``.  ``answer`` False: a sample the
        caller will not answer because a newer one is waiting (catch-up: no horizon)."""
        sup = self.stream
        sup.last_time_s = time.monotonic() if sample.stamp_s is None else float(sample.stamp_s)
        k = sup.index_of(sample.sample_index)
        index = k if k is not None else -1
        zeros = self._zero_horizon if (answer and self._zero_horizon.size) else None
        if self._mode is Mode.FAULT:
            self._last_source = None
            if sup.is_stale(k):
                return Command(index, *_ZERO, zeros)     # stale: neither counts nor resets the re-arm
            if sup.fault_sample(k, sup.valid(sample)):
                self._leave_fault()                      # re-armed: this sample at 0 V, control from the next
            self.limiter.u_prev = 0.0
            self._last = _ZERO
            return Command(index, *_ZERO, zeros)
        if sup.is_stale(k):
            return Command(index, *self._last)           # duplicate / stale: answer again
        previous = sup.last_index
        reason = sup.admit(k)
        if reason is not None:
            self._last_source = None
            return Command(index, *self._fault(reason), zeros)
        if sample.applied_u_v is not None and previous is not None and k == previous + 1:
            self._take_applied(float(sample.applied_u_v))
        self._last_source = None
        out = self._sample(sample, k)
        horizon = self._horizon() if answer and self._zero_horizon.size else None
        if horizon is not None and not np.isfinite(horizon.sum()):      # never a non-finite value out
            out, horizon = self._fault("internal error: non-finite horizon", rearmable=False), zeros
        return Command(index, *out, horizon, self._rpm)

    def _take_applied(self, applied_v: float) -> None:
        """The driver's report of the voltage applied over the period that closed (the answer to the
        previous sample, or its prediction) replaces the voltage meant, where it was used."""
        if not math.isfinite(applied_v):
            return
        delta = applied_v - self._last_u if self._last_u is not None else 0.0
        if delta != 0.0:
            if self._last_source == "law" and self._mode is Mode.TRACKING and self.law.comp is not None:
                self.law.correct_applied(delta)
            elif self._last_source == "sweep" and self._mode is Mode.IDENTIFYING:
                self.sweep.correct_last(applied_v)
        self.limiter.u_prev = applied_v

    def _horizon(self) -> np.ndarray:
        """The next H voltages if no measurement arrives: the law's prediction, the sweep, or 0 V; clamped."""
        lim = self.limiter.limit_v
        if self._last_source == "law":
            u = self.law.predict()
            if u is not None:
                if not np.isfinite(u.sum()):
                    return u                             # checked by the caller, never clamped into range
                np.minimum(u, lim, out=u)                # np.clip costs 3x as much on 50 values
                return np.maximum(u, -lim, out=u)
        elif self._last_source == "sweep":
            return np.clip(self.sweep.upcoming_v(self._zero_horizon.size), -lim, lim)
        return self._zero_horizon
    def _sample(self, s: Sample, k: int | None) -> tuple:
        cfg = self.config
        valid = self.stream.valid(s)
        if valid:
            a, b, rpm_f, cnt = float(s.eddy_a_um), float(s.eddy_b_um), float(s.speed_rpm), int(s.encoder_count)
            self.stream.good()
            y = self._sin_phi * a + self._cos_phi * b          # eq. 6.1, vertical (actuator frame)
        else:
            rpm_f, cnt = self._rpm, -1
            reason = self.stream.dropout()
            if reason is not None:
                return self._fault(reason)
            if self._mode is Mode.IDENTIFYING:
                self.abort_identification("sensor dropout during the sweep")
            y = math.nan
        # --- speed and angle
        if valid and (self._rpm <= 0 or abs(rpm_f - self._rpm) > 0.01 * cfg.rpm_tolerance_pct * self._rpm):
            self._rpm = rpm_f
            if self.gains is not None:
                self._speed_update(rpm_f)
        boundary = False
        if valid:
            boundary, lost = self.stream.track_index(bool(s.index_seen), cnt, k)
            if lost:
                self._forget_reference()
        index_seen = self.stream.index_seen
        theta = (cnt + 0.5) * self._count_scale if (valid and index_seen) else math.nan
        if boundary and index_seen:
            if self.schedule.switch_pending():
                self._rebuild_target()
            target = self.schedule.retarget(theta, self.law.speed, self.law.imbalance_phasor())
            if target is not None:
                self.law.set_target(target)
        # --- modes without control
        if self._mode is Mode.IDENTIFYING:
            return self._identification_sample(y, s if valid else None)
        if self._mode is not Mode.TRACKING or self.law.comp is None:
            self.limiter.u_prev = 0.0
            self._last = _ZERO
            return _ZERO
        self.tracking_samples += 1
        y_sub = None
        if valid and s.eddy_sub_a_um is not None and s.eddy_sub_b_um is not None \
                and len(s.eddy_sub_a_um) == len(s.eddy_sub_b_um) >= 2:
            y_sub = self._sin_phi * np.asarray(s.eddy_sub_a_um, dtype=float) \
                + self._cos_phi * np.asarray(s.eddy_sub_b_um, dtype=float)        # eq. 6.1 at each instant
            if not np.all(np.isfinite(y_sub)):
                y_sub = None
        u, sat = self.law.step(y, theta, self.schedule.profile, self.limiter.limit, y_sub)
        trim = self.schedule.trim
        if trim is not None and self.law.speed is not None:
            trim.observe(theta, self.law.speed.omega_rad_s, self._ts, y_sub if theta == theta else None)
        if not math.isfinite(u):          # never NaN out
            return self._fault("internal error: non-finite voltage", rearmable=False)
        self._last = (-u, u, sat)
        self._last_u, self._last_source = u, "law"
        return self._last

    def _identification_sample(self, y: float, s: Sample | None) -> tuple:
        rec = self.sweep
        if not rec.playing:
            self.limiter.u_prev = 0.0
            self._last = _ZERO
            return _ZERO
        u, sat = self.limiter.limit(rec.next_voltage_v(self._rpm))
        y_sub = None
        if s is not None and s.eddy_sub_a_um is not None and s.eddy_sub_b_um is not None \
                and len(s.eddy_sub_a_um) == len(s.eddy_sub_b_um):
            y_sub = self._sin_phi * np.asarray(s.eddy_sub_a_um, dtype=float) \
                + self._cos_phi * np.asarray(s.eddy_sub_b_um, dtype=float)     # eq. 6.1 at each instant
        rec.record(u, y, y_sub)
        self._last = (-u, u, sat)
        self._last_u, self._last_source = u, "sweep"
        return self._last

    # ------------------------------------------------------------------ status
    def status(self) -> ControllerStatus:
        sup, sch, law = self.stream, self.schedule, self.law
        reason = sup.fault_reason if self._mode is Mode.FAULT else (sch.last_rejection or self.sweep.message)
        ratio = self.config.cutterhead_ratio
        return ControllerStatus(
            mode=self._mode, rms_tracking_error_um=law.rms_error_um(),
            vibration_amplitude_um=ratio * law.residual.amplitude(),
            imbalance_amplitude_um=ratio * law.imbalance.amplitude(), imbalance_angle_rad=law.imbalance.angle_rad(),
            model_revision=self.model_revision, gain_revision=self.gain_revision,
            reference_revision=sch.reference.revision if sch.reference is not None else 0,
            samples_processed=sup.samples_processed, saturation_count=self.limiter.saturation_count,
            rejected_references=sch.rejected, watchdog_trips=sup.watchdog_trips, dropouts=sup.dropouts,
            fault_reason=reason, index_seen=sup.index_seen, rpm=self._rpm, harmonics=law.harmonics,
            identification_pending=self.sweep.pending, last_voltage_v=self.limiter.u_prev, rearms=sup.rearms,
            last_fault_reason=sup.last_fault_reason, index_acquired_sample=sup.index_acquired_sample,
            tracking_samples=self.tracking_samples, **self._placement_status())

    def _placement_status(self) -> dict:
        pl = self.placement
        if pl is None:
            return {}
        return {"reference_offset_um": pl.offset_cutterhead_um, "reference_clipped_um": pl.clipped_um,
                "reference_residual_tir_um": pl.residual_tir_um}

    def imbalance_estimate(self) -> tuple:
        """(X um front bearing, theta_a rad) of the uncontrolled-equivalent once-per-rev vibration."""
        return self.law.imbalance.amplitude(), self.law.imbalance.angle_rad()
