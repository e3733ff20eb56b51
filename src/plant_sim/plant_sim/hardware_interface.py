"""The boundary between the driver core and a rig: what a driver for a new machine implements.

After ros2_control's ``hardware_interface::SystemInterface``: the driver core (``driver_core``) owns the
loop, the clock, the command buffer, the commander and the counters; a hardware interface only reads the
sensors and applies two voltages.  One control period is::

    reading_k = hw.read()                 # sample k: what the sensors latched at its instant
    ... the controller answers sample k ...
    hw.write(voltage_b_v, voltage_d_v)    # applied over period k -> k+1 (already bounded by the core)
    reading_k+1 = hw.read()

A simulated interface (``simulated = True``) advances its machine by one period in ``write``, so the core
may run it in lock-step (simulated time waits for the controller) or in real time; a rig's interface
(``simulated = False``) applies in ``write`` and latches the next sample in ``read`` at the period
boundary the core waits for: real time only.

Parameters: ``parameters`` maps each parameter name of the interface to ``(default, description)``; the
driver node declares them read-only and ``from_parameters`` builds the interface from their values (a
ValueError naming the parameter on a bad one).  ``load_interface("package.module:Class")`` resolves the
driver node's ``hardware_interface`` parameter.  Plain Python, no rclpy.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import ClassVar, Sequence

from planer_tools.machine_facts import ACTUATOR_LIMIT_V

__all__ = ["DriverParameterError", "FeedReading", "HardwareInterface", "SensorReading", "build_interface",
           "check_interface", "load_interface"]


class DriverParameterError(ValueError):
    """A parameter of the driver or of its hardware interface, or an interface, that cannot configure the
    driver: the one error of a refused configuration; the message says which and why."""


@dataclass(frozen=True, slots=True)
class FeedReading:
    """The feed table's encoder, latched with the sample (optional: a rig without one leaves it None)."""

    position_counts: int
    position_mm: float
    speed_mm_s: float
    mm_per_count: float


@dataclass(frozen=True, slots=True)
class SensorReading:
    """One sample's sensor readings (the driver contract's SpindleSample fields a rig measures).

    ``angle_rad`` is NaN until the encoder's index was seen.  ``eddy_*_sub_um``: optional probe readings at
    the end of each equal part of the period the sample closes, oldest first, the last equal to
    ``eddy_*_um`` (empty: none).  ``applied_voltage_*_v``: what the amplifiers applied over that period (an
    interface without a monitor returns what it was written).  ``probe_peak_um``: the largest probe
    magnitude over the period if the interface saw more than it reports (None: the core takes the largest
    of the readings above).  ``clamped_count``/``nonfinite_count``: the interface's own running counts of
    commands it clamped or refused (0 when the core's bounds are its only ones).
    """

    time_s: float
    encoder_count: int
    revolution: int
    index_seen: bool
    angle_rad: float
    eddy_a_um: float
    eddy_b_um: float
    spindle_speed_rpm: float
    applied_voltage_b_v: float = 0.0
    applied_voltage_d_v: float = 0.0
    eddy_a_sub_um: Sequence[float] = ()
    eddy_b_sub_um: Sequence[float] = ()
    feed: FeedReading | None = None
    probe_peak_um: float | None = None
    clamped_count: int = 0
    nonfinite_count: int = 0


class HardwareInterface:
    """What a driver for a rig implements (module docstring): ``read``, ``write`` and, if the rig needs
    them, ``activate``/``deactivate``/``close``.

    Attributes a subclass sets: ``period_s`` (the control period [s]), ``voltage_limit_v`` (the rated
    amplifier range: the core never writes beyond +-this), ``simulated`` (class attribute: lock-step
    allowed) and ``parameters`` (class attribute, see the module docstring).
    """

    simulated: ClassVar[bool] = False
    parameters: ClassVar[dict[str, tuple]] = {}
    period_s: float = 1e-3
    voltage_limit_v: float = ACTUATOR_LIMIT_V

    @classmethod
    def from_parameters(cls, values: dict, *, period_s: float, realtime: bool) -> "HardwareInterface":
        """Build the interface from its parameters' values (keys: ``parameters``); ``period_s``: the
        driver's control period; ``realtime``: whether the core paces on the wall clock.  The default
        passes the values as keyword arguments with ``period_s``."""
        return cls(period_s=period_s, **values)

    def activate(self) -> None:
        """The driver obeys commands from now on (e.g. enable the amplifiers)."""

    def deactivate(self) -> None:
        """The driver writes 0 V from now on, whatever it is sent (e.g. disable the amplifiers)."""

    def read(self) -> SensorReading:
        """The current sample's readings."""
        raise NotImplementedError(f"{type(self).__name__}.read: a hardware interface must implement read()")

    def write(self, voltage_b_v: float, voltage_d_v: float) -> None:
        """Apply the two voltages [V] over the coming period (finite, within +-``voltage_limit_v``)."""
        raise NotImplementedError(f"{type(self).__name__}.write: a hardware interface must implement write()")

    def close(self, counters: dict) -> None:
        """Back to unconfigured: release the rig; ``counters``: the driver's final counters (to log)."""


def load_interface(entry_point: str) -> type[HardwareInterface]:
    """The HardwareInterface subclass named ``"package.module:Class"``; DriverParameterError if it is not one."""
    module_name, sep, class_name = str(entry_point).partition(":")
    where = f"parameter hardware_interface = {entry_point!r}"
    if not sep or not module_name or not class_name.isidentifier():
        raise DriverParameterError(f"{where}: expected 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise DriverParameterError(f"{where}: module {module_name!r} cannot be imported ({exc})") from None
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, HardwareInterface)):
        raise DriverParameterError(f"{where}: {class_name!r} in {module_name} is not a plant_sim.hardware_interface."
                             "HardwareInterface subclass")
    return cls


def build_interface(cls: type[HardwareInterface], values: dict, period_s: float, realtime: bool) -> HardwareInterface:
    """``cls.from_parameters``; its own failures other than a ValueError become one DriverParameterError naming it."""
    try:
        return cls.from_parameters(values, period_s=period_s, realtime=realtime)
    except ValueError:
        raise
    except Exception as exc:          # a traceback from the interface's own code: one line naming it instead
        raise DriverParameterError(f"hardware interface {cls.__module__}:{cls.__name__} not built: "
                             f"{type(exc).__name__}: {exc}") from None


def check_interface(hw: HardwareInterface, period_s: float) -> None:
    """The built interface's declared period and range are usable; DriverParameterError otherwise."""
    name = type(hw).__name__
    if not (math.isfinite(hw.period_s) and abs(hw.period_s - period_s) <= 1e-9 * period_s):
        raise DriverParameterError(f"{name}.period_s = {hw.period_s!r}: expected the driver's period {period_s} s")
    if not (math.isfinite(hw.voltage_limit_v) and hw.voltage_limit_v > 0):
        raise DriverParameterError(f"{name}.voltage_limit_v = {hw.voltage_limit_v!r}: expected a rated range > 0 V")
