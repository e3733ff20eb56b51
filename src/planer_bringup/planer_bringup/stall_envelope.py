"""A 300 ms controller stall during a speed step, in simulated time: does the driver's envelope hold?

Imbalance cancellation (735 g mm, zero reference) on the rig preset in lock-step.  After the loop has
settled, the controller stops answering for ``stall_periods`` samples (it is not called; as a stalled
process, it takes the queued samples when it runs again, the estimator updating on each and only the
newest answered, as ``lqg_controller`` does), and at the stall's first sample the spindle speed steps
by ``step_pct``.  Meanwhile the driver (``plant_sim.command_buffer.CommandBuffer``, the rule
``spindle_plant`` applies) has only the last command's horizon, computed for the old speed: its
cancelling voltage drifts in phase by 360 deg x f x (step) x t.

``rules`` True: the driver's envelope as configured by default (cap, speed tolerance, probe limit;
the command says its speed).  False: the rule before it (any horizon length, no speed or probe check).

Vibration: half the peak-to-peak of the cutterhead's vertical ground truth (10 kHz) within each
revolution; the uncontrolled level is the largest of those over the same window of the same machine
(same seed, same step) run without a controller.  Deterministic: the same arguments give the same
numbers.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from plant_sim.command_buffer import CommandBuffer
from spindle_control.controller import SpindleController
from spindle_control.controller_io import Command

from . import scenarios

__all__ = ["StallingDriver", "run_stall", "per_revolution_amplitudes"]


class StallingDriver:
    """The controller behind a driver (``CommandBuffer``) that reports what it applied; between
    ``stall_from`` and ``stall_to`` (control periods) the controller is not called."""

    def __init__(self, controller: SpindleController, buffer: CommandBuffer, send_speed: bool = True):
        self.controller, self.buffer, self.send_speed = controller, buffer, send_speed
        self.applied_u_v = None
        self.stall_from = self.stall_to = -1
        self.on_stall = None              # called with the sample index at the stall's first sample
        self._queued = []

    def __getattr__(self, name):
        return getattr(self.controller, name)

    def update(self, sample):
        n = sample.sample_index
        s = replace(sample, applied_u_v=self.applied_u_v)
        if n == self.stall_from and self.on_stall is not None:
            self.on_stall(n)
        if self.stall_from <= n < self.stall_to:
            self._queued.append(s)        # delivered, not taken: the controller process does not run
        else:
            for old in self._queued:
                self.controller.update(old, answer=False)
            self._queued = []
            cmd = self.controller.update(s)
            hz = cmd.horizon_u_v if cmd.horizon_u_v is not None else np.zeros(0)
            self.buffer.offer(n, cmd.voltage_b_v, cmd.voltage_d_v, -hz, hz,
                              cmd.speed_rpm if self.send_speed else 0.0, sample.speed_rpm if self.send_speed else 0.0)
        probe = max(abs(sample.eddy_a_um), abs(sample.eddy_b_um))
        if sample.eddy_sub_a_um is not None:
            probe = max(probe, max(map(abs, sample.eddy_sub_a_um)), max(map(abs, sample.eddy_sub_b_um)))
        vb, vd, _, _ = self.buffer.voltages_for(n, sample.speed_rpm, probe)
        self.applied_u_v = 0.5 * (vd - vb)
        return Command(n, vb, vd, False)


def per_revolution_amplitudes(rec: dict) -> np.ndarray:
    """Half the peak-to-peak of the cutterhead displacement within each whole revolution of ``rec``."""
    rev, y = rec["revolution"], rec["cutterhead_um"]
    edges = np.flatnonzero(np.diff(rev)) + 1
    out = [0.5 * (np.max(y[a:b]) - np.min(y[a:b])) for a, b in zip(edges[:-1], edges[1:])]
    return np.asarray(out)


def run_stall(rpm: float, model, rules: bool = True, seed: int = 0, stall_periods: int = 300,
              step_pct: float = 1.0, settle_s: float = 1.5, after_s: float = 1.0,
              buffer_kw: dict | None = None) -> dict:
    """One stall (module docstring); ``model`` an IdentificationResult or StateSpaceModel (the rig's)."""
    base, grey = scenarios._split(model)
    stepped = rpm * (1.0 + 0.01 * step_pct)
    settle = int(math.ceil(max(settle_s / 1e-3, scenarios.SETTLE_REVS * 60.0 / rpm / 1e-3)))
    measure = stall_periods + int(round(after_s / 1e-3))
    before = int(math.ceil(5 * 60.0 / rpm / 1e-3))       # five revolutions before the stall: the settled level

    # uncontrolled: the same machine, seed and step, no controller
    h0 = scenarios.Harness("rig", rpm, seed, None)
    h0.machine.set_added_imbalance(scenarios.IMBALANCE_735())
    h0.run(settle + 5)
    rec0 = h0.run(before, record=True)
    h0.machine.set_rpm(stepped)
    rec0s = h0.run(measure, record=True)
    unc = float(max(per_revolution_amplitudes(rec0).max(), per_revolution_amplitudes(rec0s).max()))

    kw = {} if rules else {"max_horizon_periods": None, "max_speed_deviation_pct": None, "probe_limit_um": None}
    buffer = CommandBuffer(**{**kw, **(buffer_kw or {})})
    ctl = SpindleController(scenarios.preset_controller_config("rig"), base, grey)
    drv = StallingDriver(ctl, buffer, send_speed=rules)
    h = scenarios.Harness("rig", rpm, seed, drv)
    h.machine.set_added_imbalance(scenarios.IMBALANCE_735())
    h.run(5)
    h.run(settle)
    rec_before = h.run(before, record=True)
    start = settle + 5 + before
    drv.stall_from, drv.stall_to = start, start + stall_periods
    drv.on_stall = lambda _n: h.machine.set_rpm(stepped)
    counts0 = list(buffer.counts)
    rec = h.run(measure, record=True)
    t_stall_end = rec["time_s"][0] + stall_periods * 1e-3
    amps = per_revolution_amplitudes(rec)
    rev_end = rec["time_s"][np.flatnonzero(np.diff(rec["revolution"])) + 1][1:]   # end time of each revolution
    during = amps[rev_end <= t_stall_end + 60.0 / stepped]        # revolutions overlapping the stall
    after = amps[rev_end > t_stall_end + 60.0 / stepped]
    used = [c - c0 for c, c0 in zip(buffer.counts, counts0)]
    st = ctl.status()
    return {
        "rpm": rpm, "stepped_rpm": stepped, "step_pct": step_pct, "stall_periods": stall_periods, "rules": rules,
        "seed": seed, "uncontrolled_um": unc,
        "controlled_before_um": float(per_revolution_amplitudes(rec_before).max()),
        "peak_during_stall_um": float(during.max()), "peak_after_stall_um": float(after.max()),
        "last_revolution_um": float(amps[-1]),
        "peak_during_over_uncontrolled": float(during.max() / unc), "peak_after_over_uncontrolled":
            float(after.max() / unc),
        "exceeds_uncontrolled": bool(max(during.max(), after.max()) > unc),
        "peak_voltage_v": float(np.max(np.abs(rec["voltage_v"]))),
        "periods": dict(zip(("fresh", "predicted", "held", "zero"), used)),
        "driver_watchdog_trips": buffer.watchdog_trips, "envelope": buffer.envelope_counters(),
        "controller_mode": str(st.mode), "model_order": base.order,
    }
