"""What crosses the controller's boundary each sample: ``Sample`` in, ``Command`` out; ``Mode`` and
``ControllerStatus`` for the status.

Like ros2_control's ``controller_interface`` (the whole per-cycle contract is ``update``), the
controller has one per-sample entry point, ``SpindleController.update(Sample) -> Command``.
``Mode`` values are the ``MODE_*`` constants of planer_msgs/ControllerStatus.
"""
from __future__ import annotations

import enum
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Sample", "Command", "Mode", "ControllerStatus"]


class Mode(enum.Enum):
    """Controller mode; the values are ControllerStatus.MODE_* (planer_msgs)."""

    IDLE = 0            # no model: 0 V
    IDENTIFYING = 1     # sine sweep, then 0 V until ``finish_identification``
    TRACKING = 2        # control on (with a zero reference: vibration control)
    FAULT = 3           # 0 V; a stream fault re-arms by itself, any other is latched until ``reset_fault``

    def __str__(self) -> str:
        return self.name.lower()


@dataclass(frozen=True, slots=True)
class Sample:
    """One encoder-synchronised sample (planer_msgs/SpindleSample without the header).

    Not validated here: an invalid value (NaN probe, count out of range) is a dropout for the
    stream supervision, not an exception.  ``stamp_s`` None = the controller's monotonic clock.
    ``applied_u_v``: u = (V_D - V_B) / 2 as the driver applied it (None = as commanded); the
    estimator and the identification use it instead of the voltage they meant to apply.
    """

    sample_index: int
    encoder_count: int
    index_seen: bool
    eddy_a_um: float
    eddy_b_um: float
    speed_rpm: float
    stamp_s: float | None = None
    applied_u_v: float | None = None   # push-pull voltage the driver applied over the period this sample closes
    eddy_sub_a_um: object = None       # probe A at M equal steps within that period (last = eddy_a_um); None = not read
    eddy_sub_b_um: object = None       # probe B, the same instants


@dataclass(frozen=True, slots=True)
class Command:
    """The answer to one sample: push-pull voltages (V_B = -V_D) and whether a limit acted.

    ``horizon_u_v``: u = V_D = -V_B for samples sample_index + 1 .. + H if no newer command
    arrives (the command horizon, ``horizon.py``); None = no horizon.  ``speed_rpm``: the spindle
    speed the command and its horizon were computed for (0 = unknown; ActuatorCommand.speed_rpm).
    """

    sample_index: int
    voltage_b_v: float
    voltage_d_v: float
    saturated: bool
    horizon_u_v: np.ndarray | None = None
    speed_rpm: float = 0.0


@dataclass(frozen=True)
class ControllerStatus:
    """Snapshot for planer_msgs/ControllerStatus (plus diagnostics).

    rearms: stream faults left by the re-arm policy.  last_fault_reason: the latest fault's reason,
    kept after a re-arm (``fault_reason`` is empty outside ``fault``).  index_acquired_sample: the
    sample index at which this controller last acquired the index (-1 = not acquired since start or
    re-arm).  tracking_samples: samples answered in ``Mode.TRACKING``.
    """

    mode: Mode
    rms_tracking_error_um: float
    vibration_amplitude_um: float
    imbalance_amplitude_um: float
    imbalance_angle_rad: float
    model_revision: int
    gain_revision: int
    reference_revision: int
    samples_processed: int
    saturation_count: int
    rejected_references: int
    watchdog_trips: int
    dropouts: int
    fault_reason: str
    index_seen: bool
    rpm: float
    harmonics: int
    identification_pending: bool
    last_voltage_v: float
    reference_offset_um: float = 0.0          # common offset of the knives' targets, cutterhead, + = up
    reference_clipped_um: tuple = ()          # per knife, cutterhead: what the reach clipped off
    reference_residual_tir_um: float = 0.0    # TIR left by the placed reference, cutterhead
    rearms: int = 0
    last_fault_reason: str = ""
    index_acquired_sample: int = -1
    tracking_samples: int = 0

    def to_dict(self) -> dict:
        """Plain values (``mode`` by its name, e.g. 'tracking'), for JSON and logs."""
        d = asdict(self)
        d["mode"] = str(self.mode)
        return d
