"""The one lock-step loop of the in-process machine: plant and controller, one control period at a time.

Every control period the controller answers the latest sample with (V_B, V_D) (none: 0 V, the
passive spindle) and the plant applies them over ``oversample`` sub-steps of its own (10 for
the rig preset: 10 kHz ground truth between the 1 kHz control samples), as the driver contract's
``hold`` says (``plant_sim.machine.HOLDS``): ``zoh`` holds the set-point over the period, ``linear``
ramps from the previous set-point to the new one in ``oversample`` steps (the new one reached at the
period's end; a one-period interpolation delay, as a motion controller's set-point interpolation).
``scenarios.Harness`` and ``cutting.CuttingMachine`` both advance their machine through
``LockStep.run``; what each records is a callback, so the loop itself exists once.
"""
from __future__ import annotations

import numpy as np

from spindle_control.controller_io import Sample

__all__ = ["LockStep"]


class LockStep:
    """Advances ``machine`` (``plant_sim.machine.SimulatedSpindle``) in control periods."""

    def __init__(self, machine, oversample: int, truth: bool = False):
        """``truth``: fill ``self.truth`` with the machine's sub-step ground truth every step
        (``SimulatedSpindle.step(..., truth)``), for a machine stepped once per period.  The hold
        is the machine's (``machine.config.hold``): stepped once per period the machine applies it
        itself, stepped ``oversample`` times this loop does (see module docstring)."""
        hold = machine.config.hold
        self.machine = machine
        self.oversample = int(oversample)
        self.hold = hold
        self._ramp = np.arange(1, self.oversample + 1) / self.oversample   # fraction of the step reached
        self._prev = (0.0, 0.0)           # the previous period's set-points (V_B, V_D), for ``linear``
        self.reading = machine.last_reading
        self.truth = np.zeros((machine.truth_substeps, 2)) if truth else None
        self._sub = (None, None)          # the probe readings within the period that ``reading`` closed

    def run(self, periods: int, controller=None, on_step=None, on_period=None) -> None:
        """``periods`` control periods with ``controller`` (None: 0 V).

        ``on_step(reading)`` after every plant sub-step; ``on_period(k, reading)`` after every
        control period, returning True stops the loop there.  With ``oversample`` > 1 each sample
        carries the probe readings of the sub-steps of the period it closes (probe oversampling).
        """
        m, os_ = self.machine, self.oversample
        step = m.step if self.truth is None else (lambda vb, vd, _s=m.step, _t=self.truth: _s(vb, vd, _t))
        r = self.reading
        sub_a, sub_b = self._sub
        linear = self.hold == "linear"
        for k in range(periods):
            if controller is not None:
                cmd = controller.update(Sample(r.sample_index // os_, r.encoder_count, r.index_seen, r.eddy_a_um,
                                               r.eddy_b_um, r.rpm, r.time_s, None, sub_a, sub_b))
                vb, vd = cmd.voltage_b_v, cmd.voltage_d_v
            else:
                vb = vd = 0.0
            if os_ > 1:
                sub_a, sub_b = [0.0] * os_, [0.0] * os_
                if linear:
                    pb, pd = self._prev
                    vbs = (pb + (vb - pb) * self._ramp).tolist() if vb == vb else [vb] * os_
                    vds = (pd + (vd - pd) * self._ramp).tolist() if vd == vd else [vd] * os_
                    self._prev = (vb if vb == vb else pb, vd if vd == vd else pd)
                else:
                    vbs, vds = (vb,) * os_, (vd,) * os_
                for i in range(os_):
                    r = step(vbs[i], vds[i])
                    sub_a[i], sub_b[i] = r.eddy_a_um, r.eddy_b_um
                    if on_step is not None:
                        on_step(r)
            elif on_step is None:
                r = step(vb, vd)
            else:
                r = step(vb, vd)
                on_step(r)
            if on_period is not None and on_period(k, r):
                break
        self.reading = r
        self._sub = (sub_a, sub_b)
