"""replay: a driver that plays a recorded sensor log through the spindle_plant topics.

Publishes SpindleSample with the same QoS, frames and units as spindle_plant (README "Driver
boundary"), paced by the log's own time stamps divided by ``rate_factor``. Commands that answer
its samples are counted but cannot act on a recording.  With ``loop`` the log plays again and again
as one continuing stream: sample_index, stamp and revolution keep increasing across the seam (the
contract), while probe readings, encoder count and index state start over from the log's first
sample (a jump in angle unless the log holds whole revolutions; before the log's index the angle is
again unknown).

Diagnostics: "replay: playback" on /diagnostics at 1 Hz (hardware_id "replay-log"): samples published per
second over the window against the log's rate times ``rate_factor`` (WARN beyond
``diagnostics.RATE_TOLERANCE`` while playing), the position in the log, loops and commands seen.
"""
import math
import sys
import time

from rclpy.node import Node

from planer_msgs.msg import ActuatorCommand, SpindleSample
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.node_main import run_node
from planer_tools.ros_params import declare

from .replay import read_log
from .spindle_plant_node import _stamp

MATCH_SETTLE_S = 0.3


class ReplayNode(Node):
    def __init__(self, **kwargs):
        super().__init__("replay", **kwargs)
        # Every parameter is read once, here: read-only, so that a set at run time is refused ("read-only")
        # rather than accepted and ignored.
        d = lambda *a, **k: declare(self, *a, read_only=True, **k)  # noqa: E731
        path = d("log_path", "", "CSV sensor log to play (see plant_sim/replay.py)")
        self.rate_factor = d("rate_factor", 1.0, "playback speed, 1.0 = as recorded, 0.001..1000",
                             float_range=(1e-3, 1e3))
        self.loop = d("loop", False, "start again at the end of the log")
        self.wait_for_subscribers = d("wait_for_subscribers", 0, "start playing once this many subscribers listen",
                                      int_range=(0, 1000))
        if not path:
            raise ValueError("parameter log_path is empty: expected the path of a CSV sensor log")
        self.samples = read_log(path)
        self.next = 0
        self.loops = 0             # completed passes through the log (loop mode)
        self.commands_seen = 0
        self.finished = False
        self.pub = self.create_publisher(SpindleSample, contract.SPINDLE_SAMPLE, contract.CONTROL_STREAM)
        self.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command,
                                 contract.CONTROL_STREAM)
        self._t_log0 = self.samples[0].time_s
        self._t_wall0 = None        # set when playback starts
        self._done_wall = None
        self._ready_since = None    # when the wanted subscribers were first all there
        dt = self.samples[1].time_s - self.samples[0].time_s if len(self.samples) > 1 else 1e-3
        self._period_s = dt
        # one pass in stream time and revolutions, so that a looped stream keeps counting forward
        self._span_s = self.samples[-1].time_s - self.samples[0].time_s + dt
        self._span_revs = self.samples[-1].revolution - self.samples[0].revolution + 1
        self.create_timer(max(dt / self.rate_factor, 1e-4), self._on_tick)
        self.published = 0
        self._window = (time.monotonic(), 0)          # start of the report window, published then
        self.diagnostics = DiagnosticReporter(self, "playback", "replay-log", self._judge)

    def _judge(self, advance: bool):
        """(level, message, values) over the report window: the playback rate against the log's."""
        now = time.monotonic()
        t0, n0 = self._window
        rate_hz = (self.published - n0) / (now - t0) if now > t0 else math.nan
        expected_hz = self.rate_factor / self._period_s
        playing = self._t_wall0 is not None and self._done_wall is None
        if advance:
            self._window = (now, self.published)
        level = diag.rate_level(rate_hz, expected_hz, judge=playing and now - t0 > 0.5)
        state = "playing" if playing else ("played" if self._done_wall is not None else "waiting for subscribers")
        message = state if level == diag.OK else f"{state}: {diag.rate_problem(rate_hz, expected_hz)}"
        return level, message, {"state": state, "sample_rate_hz": rate_hz, "expected_rate_hz": expected_hz,
                                "rate_checked": playing, "published": self.published,
                                "log_position": self.next, "log_samples": len(self.samples), "loops": self.loops,
                                "commands_seen": self.commands_seen}

    def _on_command(self, _msg):
        self.commands_seen += 1

    def _on_tick(self):
        if self._done_wall is not None:
            # Linger briefly so reliable delivery of the last samples completes before exit.
            self.finished = time.monotonic() - self._done_wall > 0.5
            return
        if self._t_wall0 is None:
            if self.pub.get_subscription_count() < self.wait_for_subscribers:
                self._ready_since = None
                return
            # DDS matches a reader and a writer one side at a time: a writer that publishes the instant it
            # sees the reader can lose the first samples on the reader's side.  Wait a moment for both sides.
            now = time.monotonic()
            if self.wait_for_subscribers and self._ready_since is None:
                self._ready_since = now
            if self.wait_for_subscribers and now - self._ready_since < MATCH_SETTLE_S:
                return
            self._t_wall0 = now
            self._window = (now, self.published)      # the rate is judged from the first sample on
        due = self._t_log0 + (time.monotonic() - self._t_wall0) * self.rate_factor
        while self.next < len(self.samples) and self.samples[self.next].time_s <= due:
            s = self.samples[self.next]
            period = (s.time_s - self.samples[self.next - 1].time_s) if self.next else (
                self._period_s if self.loops else 0.0)
            self.pub.publish(SpindleSample(
                sample_index=self.loops * len(self.samples) + self.next,
                stamp=_stamp(s.time_s + self.loops * self._span_s), period_s=period, encoder_count=s.encoder_count,
                revolution=s.revolution + (self.loops * self._span_revs if s.index_seen else 0),
                index_seen=s.index_seen,
                angle_rad=2 * math.pi * s.encoder_count / 2000 if s.index_seen else math.nan,
                eddy_a_um=s.eddy_a_um, eddy_b_um=s.eddy_b_um, spindle_speed_rpm=s.spindle_speed_rpm))
            self.next += 1
            self.published += 1
        if self.next >= len(self.samples):
            if self.loop:
                self.next, self._t_wall0 = 0, time.monotonic()
                self.loops += 1
            else:
                self._done_wall = time.monotonic()


def main(argv=None) -> int:
    return run_node(ReplayNode, argv)


if __name__ == "__main__":
    sys.exit(main())
