"""planer_msgs <-> spindle_control core types (the only place that knows both)."""
import array
import math

import numpy as np
from std_msgs.msg import Header

from planer_msgs.action import Identify
from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_msgs.msg import ControllerStatus as ControllerStatusMsg
from planer_msgs.msg import RunoutReference as RunoutReferenceMsg
from planer_tools import frames

from .control_loop import Incoming
from .controller_io import Command, Mode, Sample
from .identification_job import Outcome, Phase
from .reference import RunoutReference

SHAPES = {RunoutReferenceMsg.SHAPE_RECTANGULAR: "rectangular", RunoutReferenceMsg.SHAPE_TRAPEZOIDAL: "trapezoidal"}
MODE_CODES = {Mode.IDLE: ControllerStatusMsg.MODE_IDLE, Mode.IDENTIFYING: ControllerStatusMsg.MODE_IDENTIFYING,
              Mode.TRACKING: ControllerStatusMsg.MODE_TRACKING, Mode.FAULT: ControllerStatusMsg.MODE_FAULT}


def reference_from_msg(msg: RunoutReferenceMsg) -> RunoutReference:
    """Raises ValueError (with the reason) for an unknown pulse shape; the controller validates the rest."""
    if msg.pulse_shape not in SHAPES:
        raise ValueError(f"pulse_shape {msg.pulse_shape}: expected {sorted(SHAPES)} (RECTANGULAR, TRAPEZOIDAL)")
    return RunoutReference(runout_um=tuple(float(v) for v in msg.runout_um),
                           knife_position_counts=tuple(int(c) for c in msg.knife_position_counts),
                           reference_knife=int(msg.reference_knife), pulse_shape=SHAPES[msg.pulse_shape],
                           pulse_width_fraction=float(msg.pulse_width_fraction), rise_time_s=float(msg.rise_time_s),
                           fall_time_s=float(msg.fall_time_s), revision=int(msg.revision))


def reference_to_msg(ref: RunoutReference, source: int = RunoutReferenceMsg.SOURCE_STATIC,
                     publisher: str = "", stamp=None) -> RunoutReferenceMsg:
    """``publisher``: the issuing node's fully qualified name (controllers take references from known ones);
    ``stamp``: when it is issued (builtin_interfaces/Time; None = 0)."""
    shape = next(code for code, name in SHAPES.items() if name == ref.pulse_shape)
    header = Header(frame_id=frames.CUTTERHEAD) if stamp is None else Header(stamp=stamp, frame_id=frames.CUTTERHEAD)
    return RunoutReferenceMsg(header=header, revision=int(ref.revision), source=source, runout_um=list(ref.runout_um),
                              knife_position_counts=list(ref.knife_position_counts),
                              reference_knife=int(ref.reference_knife), pulse_shape=shape,
                              pulse_width_fraction=float(ref.pulse_width_fraction),
                              rise_time_s=float(ref.rise_time_s), fall_time_s=float(ref.fall_time_s),
                              publisher=publisher)


def status_to_msg(status, stamp) -> ControllerStatusMsg:
    def finite(v):
        return float(v) if math.isfinite(v) else 0.0
    return ControllerStatusMsg(
        header=Header(stamp=stamp, frame_id=frames.CUTTERHEAD), mode=MODE_CODES[status.mode],
        rms_tracking_error_um=finite(status.rms_tracking_error_um),
        vibration_amplitude_um=finite(status.vibration_amplitude_um), model_revision=status.model_revision,
        gain_revision=status.gain_revision, reference_revision=status.reference_revision,
        samples_processed=status.samples_processed, saturation_count=status.saturation_count,
        rejected_references=status.rejected_references, watchdog_trips=status.watchdog_trips,
        fault_reason=status.fault_reason, reference_offset_um=finite(status.reference_offset_um),
        reference_clipped_um=[finite(v) for v in status.reference_clipped_um],
        reference_residual_tir_um=finite(status.reference_residual_tir_um), rearms=status.rearms,
        last_fault_reason=status.last_fault_reason, index_acquired_sample=status.index_acquired_sample,
        tracking_samples=status.tracking_samples)


def incoming_from_msg(s: SpindleSample) -> Incoming:
    """A SpindleSample for ``ControlLoop.handle``; empty sub-sample arrays are None (not read)."""
    sub_a, sub_b = (s.eddy_a_sub_um, s.eddy_b_sub_um) if len(s.eddy_a_sub_um) else (None, None)
    return Incoming(Sample(s.sample_index, s.encoder_count, s.index_seen, s.eddy_a_um, s.eddy_b_um,
                           s.spindle_speed_rpm, None, 0.5 * (s.applied_voltage_d_v - s.applied_voltage_b_v),
                           sub_a, sub_b), s.applied_command_index, s.applied_source, s.commander)


def command_to_msg(cmd: Command, sample: SpindleSample, commander: str) -> ActuatorCommand:
    """The ActuatorCommand answering ``sample`` (its index and stamp) with a core ``Command``; the horizon
    (u = V_D = -V_B) goes as array.array, taken by the message as is rather than checked value by value."""
    msg = ActuatorCommand(header=Header(stamp=sample.header.stamp, frame_id=frames.ACTUATOR),
                          sample_index=sample.sample_index,
                          voltage_b_v=cmd.voltage_b_v, voltage_d_v=cmd.voltage_d_v, saturated=cmd.saturated,
                          commander=commander, speed_rpm=cmd.speed_rpm)
    if cmd.horizon_u_v is not None:
        u = cmd.horizon_u_v
        msg.horizon_voltage_d_v = array.array("d", u.tobytes())
        msg.horizon_voltage_b_v = array.array("d", np.negative(u).tobytes())
    return msg


def identify_feedback(phase: Phase, progress: float, samples: int) -> Identify.Feedback:
    """The Identify action's feedback for one ``IdentificationJob`` report."""
    return Identify.Feedback(phase=int(phase), phase_name=phase.label, progress=progress, samples=samples)


def identify_result(outcome: Outcome, gain_revision: int) -> Identify.Result:
    """The Identify action's result for how the job ended; ``gain_revision``: the controller's now."""
    return Identify.Result(success=outcome.success, message=outcome.message, fit_pct=outcome.fit_pct,
                           model_order=outcome.model_order, gain_revision=gain_revision)
