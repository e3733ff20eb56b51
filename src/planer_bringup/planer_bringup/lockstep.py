"""The in-process transport of the driver core: ``DriverCore`` in lock-step, the controller called directly.

On the graph ``spindle_plant`` publishes each sample and closes the period when the controller's answer
arrives (``DriverCore.offer``).  Here the same core, around the same hardware interface
(``plant_sim.simulator_interface.SimulatorInterface``), hands each sample to ``controller.update`` and
offers the answer back, horizon included: the command buffer and its envelope, the bounds, the applied
voltages and the counters are the driver's, the set-point hold the machine's (``plant_sim.machine.HOLDS``).
The controller's sample is the one ``lqg_controller`` builds from a SpindleSample
(``spindle_control.ros_conversions.incoming_from_msg``): the probes within the period and the push-pull
voltage applied over it.  No controller: the passive spindle, 0 V answered (the graph's controller before
identification).
"""
from __future__ import annotations

import numpy as np

from plant_sim.driver_core import DriverConfig, DriverCore
from spindle_control.controller_io import Sample

__all__ = ["LockStep"]

_NONE = np.zeros(0)


class LockStep:
    """``DriverCore`` in lock-step around ``hardware`` (module docstring); armed, sample 0 published."""

    def __init__(self, hardware, config: DriverConfig | None = None):
        self.hardware = hardware
        self._sample = None
        self.core = DriverCore(hardware, config or DriverConfig(period_s=hardware.period_s), self._emit)
        self.core.arm()
        self.core.publish_sample()

    def _emit(self, sample, late: bool) -> None:
        self._sample = sample

    @property
    def reading(self):
        """The current sample's ``SensorReading``."""
        return self.core.reading

    def run(self, periods: int, controller=None, on_period=None) -> None:
        """``periods`` control periods with ``controller`` (``update(Sample) -> Command``; None: 0 V).

        ``on_period(k, reading)`` after every period; returning True stops the loop there."""
        core = self.core
        for k in range(periods):
            s = self._sample
            n, r = s.index, s.reading
            if controller is None:
                core.offer(n, 0.0, 0.0)
            else:
                sub = bool(len(r.eddy_a_sub_um))
                cmd = controller.update(Sample(n, r.encoder_count, r.index_seen, r.eddy_a_um, r.eddy_b_um,
                                               r.spindle_speed_rpm, r.time_s,
                                               0.5 * (r.applied_voltage_d_v - r.applied_voltage_b_v),
                                               r.eddy_a_sub_um if sub else None, r.eddy_b_sub_um if sub else None))
                hz = cmd.horizon_u_v if cmd.horizon_u_v is not None else _NONE
                core.offer(n, cmd.voltage_b_v, cmd.voltage_d_v, -hz, hz, cmd.speed_rpm)
            if on_period is not None and on_period(k, core.reading):
                break
