"""Drivers that do less than spindle_plant: no ``mode`` parameter and no ``commander`` (taken for real
time, the loop closes with every default), and applied voltages left at the message defaults (the
controller notices, says so at ERROR naming the fields, and uses the voltages it commanded).

``BareDriver`` is a driver written from the README's driver contract with a plain rclpy Node: the
simulated machine, the contract's command buffer, lock-step on the commands (50 ms timeout).
"""
import math
import statistics
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract, frames
from plant_sim.command_buffer import ZERO, CommandBuffer
from plant_sim.machine import SimulatedSpindle, SpindleConfig
from spindle_control.controller_io import Mode
from spindle_control.lqg_controller_node import LqgControllerNode
from spindle_control.runout_reference_node import RunoutReferenceNode

pytestmark = pytest.mark.graph

TIMEOUT_S = 0.05


class BareDriver(Node):
    """No parameters of its own; ``report_applied`` False leaves the applied_* fields at their defaults,
    ``name_commander`` False leaves ``commander`` empty."""

    def __init__(self, context, report_applied=True, name_commander=True):
        super().__init__("bare_driver", context=context)
        self.machine = SimulatedSpindle(SpindleConfig(rpm=3000.0), seed=3)
        self.buffer = CommandBuffer()
        self.report_applied, self.name_commander = report_applied, name_commander
        self.k, self.waiting, self.published_s = 0, False, 0.0
        self.applied = (0.0, 0.0, ZERO, -1)
        self.commander = ""
        self.pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command,
                                 contract.CONTROL_STREAM)
        self.create_timer(TIMEOUT_S / 2, self._on_timer)

    def _publish(self):
        r = self.machine.last_reading
        sec = int(r.time_s)
        msg = SpindleSample(sample_index=self.k, period_s=1e-3, encoder_count=r.encoder_count,
                            revolution=r.revolution, index_seen=r.index_seen, angle_rad=r.angle_rad,
                            eddy_a_um=r.eddy_a_um, eddy_b_um=r.eddy_b_um, spindle_speed_rpm=r.rpm)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, int((r.time_s - sec) * 1e9)
        msg.header.frame_id = frames.SENSOR
        if self.report_applied:
            vb, vd, src, m = self.applied
            msg.applied_voltage_b_v, msg.applied_voltage_d_v, msg.applied_source = vb, vd, src
            msg.applied_command_index = m
        if self.name_commander:
            msg.commander = self.commander
        self.waiting, self.published_s = True, time.monotonic()
        self.pub.publish(msg)

    def _advance(self):
        r = self.machine.last_reading
        vb, vd, src, m = self.buffer.voltages_for(self.k, r.rpm, max(abs(r.eddy_a_um), abs(r.eddy_b_um)))
        r = self.machine.step(vb, vd)
        self.buffer.record_applied(r.applied_voltage_b_v, r.applied_voltage_d_v)
        self.applied = (r.applied_voltage_b_v, r.applied_voltage_d_v, src, m)
        self.k += 1
        self._publish()

    def _on_command(self, msg):
        if msg.sample_index > self.k:
            return
        self.commander = msg.commander
        self.buffer.offer(msg.sample_index, msg.voltage_b_v, msg.voltage_d_v, msg.horizon_voltage_b_v,
                          msg.horizon_voltage_d_v, msg.speed_rpm)
        if msg.sample_index == self.k and self.waiting:
            self.waiting = False
            self._advance()

    def _on_timer(self):
        if not self.waiting and self.k == 0:
            if self.count_subscribers(contract.SPINDLE_SAMPLE) and self.count_publishers(contract.ACTUATOR_COMMAND):
                self._publish()
        elif self.waiting and time.monotonic() - self.published_s > TIMEOUT_S:
            self.waiting = False
            self._advance()


class Watcher(Node):
    def __init__(self, context):
        super().__init__("watcher", context=context)
        self.diagnostics = []
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self.diagnostics.append, 10)

    def controller_errors(self):
        return [s for d in self.diagnostics for s in d.status
                if s.name.startswith("lqg_controller") and s.level == s.ERROR]


def _identify_and_track(driver, ctl, watcher, wait_for, identify_call):
    call = identify_call(watcher)
    wait_for(call.ready, what="the Identify action")
    wait_for(lambda: driver.k > 100, timeout_s=30, what="the loop closing")
    call.send()
    wait_for(call.done, timeout_s=400, what="identification")   # 2-15 s alone; once ~170 s in a full run (cause open)
    res = call.result()
    assert res.success, res.message
    assert res.fit_pct > 90.0
    start = driver.k
    wait_for(lambda: driver.k > start + 4000, timeout_s=120, what="4 s of tracking")
    st = ctl.controller.status()
    assert st.mode is Mode.TRACKING and st.reference_revision >= 1, st
    assert _median_rms_um(driver, ctl, wait_for) < RMS_BAR_UM, st
    return res


# The status' rms is over the last revolution: 20 samples at 3000 rpm, so one snapshot scatters; the median
# of 25 snapshots over about a second is what is judged.  Measured with this driver: 1.43-1.52 um per
# snapshot, 1.47 um median; open loop the 12 um peak-to-peak run-out reference alone is 1.26 x 4.24 = 5.3 um
# rms at the cutterhead.  The bar is what the two-head graph test holds its loops to.
RMS_BAR_UM = 2.0


def _median_rms_um(driver, ctl, wait_for, snapshots=25):
    values = []
    for _ in range(snapshots):
        k = driver.k
        wait_for(lambda: driver.k >= k + 40, timeout_s=30, what="two more revolutions")
        values.append(ctl.controller.status().rms_tracking_error_um)
    assert all(math.isfinite(v) for v in values), values
    return statistics.median(values)


@pytest.mark.realtime       # the test's own driver paces itself on the wall clock: its tracking depends on scheduling
def test_a_driver_without_mode_or_commander_closes_the_loop_with_every_default(ros_context, spin_nodes,
                                                                               wait_for, identify_call):
    """About 30 s: a whole Identify (the default 10 s sweep, lock-step over DDS) and 4 s of tracking."""
    driver = BareDriver(ros_context, report_applied=True, name_commander=False)
    ctl = LqgControllerNode(context=ros_context)
    watcher = Watcher(ros_context)
    spin_nodes(driver, ctl, RunoutReferenceNode(context=ros_context), watcher)
    wait_for(lambda: ctl._plant_modes and all(m is not None for m in ctl._plant_modes.values()),
             what="the driver's mode looked up")
    assert list(ctl._plant_modes.values()) == ["unknown"] and ctl._wall_watchdog    # taken for real time
    _identify_and_track(driver, ctl, watcher, wait_for, identify_call)
    assert ctl._applied.trusted and not watcher.controller_errors()
    assert ctl.controller.status().watchdog_trips == 0


@pytest.mark.realtime       # the test's own driver paces itself on the wall clock: its tracking depends on scheduling
def test_a_driver_that_does_not_report_applied_voltages_is_noticed_and_identify_still_works(ros_context, spin_nodes,
                                                                                          wait_for, identify_call):
    """About 35 s: a whole Identify (the default 10 s sweep, lock-step over DDS) and 5 s of tracking."""
    driver = BareDriver(ros_context, report_applied=False)
    ctl = LqgControllerNode(context=ros_context)
    watcher = Watcher(ros_context)
    spin_nodes(driver, ctl, RunoutReferenceNode(context=ros_context), watcher)
    wait_for(lambda: not ctl._applied.trusted, timeout_s=30, what="the missing reports noticed")
    # `window` (10) judged samples that do not follow; the first answers command 0 V, which the defaults match
    assert ctl._applied.changed_after <= 12, ctl._applied.changed_after
    wait_for(watcher.controller_errors, timeout_s=5, what="ERROR on /diagnostics")
    message = watcher.controller_errors()[-1].message
    assert all(f in message for f in ("applied_voltage_b_v", "applied_voltage_d_v", "applied_command_index")), message
    _identify_and_track(driver, ctl, watcher, wait_for, identify_call)
    driver.report_applied = True                    # the reports appear: taken again
    wait_for(lambda: ctl._applied.trusted, timeout_s=10, what="the reports taken back")
    start = driver.k
    wait_for(lambda: driver.k > start + 1000, timeout_s=60, what="1 s more of tracking")
    assert ctl.controller.status().mode is Mode.TRACKING
    assert _median_rms_um(driver, ctl, wait_for) < RMS_BAR_UM
