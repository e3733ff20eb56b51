"""runout_reference: publishes the static (measured) knife run-outs as a latched RunoutReference.

The operator's entry point for run-out compensation: parameters hold the run-outs measured on
the cutterhead (Tables 8.6-8.7 conventions); a parameter change publishes a new revision, newer
than any on the topic (the vision loop's corrections included). The
reference is checked here for what it can know alone (finite, consistent lengths, reference knife
at 0); the controller checks it again against its cutterhead and actuator reach.

Diagnostics: "runout_reference: reference" (hardware_id "cutterhead", whose run-outs it holds) at 1 Hz:
its revision, the newest revision on the topic, references published per second (it publishes on a
parameter change, not in step with the encoder) and the refused changes.  Levels:
``planer_tools.diagnostics.reference_level`` (WARN while the newest parameter change is refused).
"""
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from planer_msgs.msg import RunoutReference as RunoutReferenceMsg
from planer_tools import contract
from planer_tools import diagnostics as diag
from planer_tools.diagnostic_reporter import DiagnosticReporter
from planer_tools.node_main import run_node
from planer_tools.machine_facts import TABLE_8_7_KNIFE_COUNTS
from planer_tools.ros_params import declare

from .reference import ReferenceError, RunoutReference
from .ros_conversions import reference_to_msg

DIAGNOSTIC_TASK = "reference"   # status name "runout_reference: reference"
HARDWARE_ID = "cutterhead"      # the knives whose measured run-outs it publishes
FIELDS = ("runouts_um", "knife_positions_counts", "reference_knife", "pulse_shape", "pulse_width_fraction",
          "rise_time_s", "fall_time_s")


class RunoutReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__("runout_reference", **kwargs)
        d = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        d("runouts_um", [0.0, -12.0, -2.0, 1.0],
          "run-out per knife [um] relative to the reference knife; the default is the exact run-outs of the "
          "Table 8.7 example cutterhead (the simulated plant's, which no measurement gives): enter your "
          "machine's own dial-gauge readings here")
        d("knife_positions_counts", list(TABLE_8_7_KNIFE_COUNTS), "encoder count at which each knife is lowest")
        d("reference_knife", 0, "0-based reference knife (its run-out is 0)")
        d("pulse_shape", "trapezoidal", "'trapezoidal' or 'rectangular'")
        d("pulse_width_fraction", 0.5, "pulse width as a fraction of the knife-passing period")
        d("rise_time_s", 0.0, "trapezoid rise time [s]")
        d("fall_time_s", 0.0, "trapezoid fall time [s]")
        # read once, for the first reference (later ones count on from the topic): read-only, a set is refused
        self.revision = d("first_revision", 1, "revision of the first reference published",
                          int_range=(1, 2**31 - 1), read_only=True)
        self.latest_seen = 0   # highest revision on the topic (the vision loop publishes corrections too)
        self.pub = self.create_publisher(RunoutReferenceMsg, contract.RUNOUT_REFERENCE, contract.LATCHED)
        self.create_subscription(RunoutReferenceMsg, contract.RUNOUT_REFERENCE, self._on_reference, contract.LATCHED)
        self.published = 0
        self.refused = 0
        self.refusal = ""      # why the newest parameter change was refused ("" = applied)
        self._diag_base = (time.monotonic(), 0)   # t, published
        self.diagnostics = DiagnosticReporter(self, DIAGNOSTIC_TASK, HARDWARE_ID, self._judge)
        self._publish(self._reference({}))
        self.add_on_set_parameters_callback(self._on_set)

    def _publish(self, reference: RunoutReference):
        self.pub.publish(reference_to_msg(reference, publisher=self.get_fully_qualified_name(),
                                          stamp=self.get_clock().now().to_msg()))
        self.published += 1

    def _reference(self, changes: dict) -> RunoutReference:
        v = {name: changes.get(name, self.get_parameter(name).value) for name in FIELDS}
        ref = RunoutReference(runout_um=tuple(v["runouts_um"]),
                              knife_position_counts=tuple(v["knife_positions_counts"]),
                              reference_knife=v["reference_knife"], pulse_shape=v["pulse_shape"],
                              pulse_width_fraction=v["pulse_width_fraction"], rise_time_s=v["rise_time_s"],
                              fall_time_s=v["fall_time_s"], revision=self.revision)
        try:
            ref.validate(knife_count=len(ref.runout_um))
        except ReferenceError as exc:
            raise ValueError(f"run-out reference refused: {exc}") from None
        return ref

    def _on_reference(self, msg: RunoutReferenceMsg):
        self.latest_seen = max(self.latest_seen, int(msg.revision))

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in FIELDS}
        if not changes:
            return SetParametersResult(successful=True)
        previous = self.revision
        try:
            # newer than anything on the topic, so the controller's status tells which one is in use
            self.revision = max(self.revision, self.latest_seen) + 1
            reference = self._reference(changes)
        except ValueError as exc:
            self.revision = previous
            self.refused += 1
            self.refusal = str(exc)
            return SetParametersResult(successful=False, reason=str(exc))
        self.refusal = ""
        self._publish(reference)
        return SetParametersResult(successful=True)

    def _judge(self, advance: bool):
        """(level, message, values) over the window since the last 1 Hz report; ``advance`` starts the next."""
        now = time.monotonic()
        t0, published0 = self._diag_base
        if advance:
            self._diag_base = (now, self.published)
        w = diag.ReferenceWindow(revision=self.revision, window_s=max(now - t0, 1e-6),
                                 published=self.published - published0, refusal=self.refusal)
        level, message = diag.reference_level(w)
        values = {"revision": self.revision, "latest_revision_on_topic": max(self.latest_seen, self.revision),
                  "references_published": self.published, "changes_refused": self.refused,
                  "last_refusal": self.refusal or "none", "window_s": w.window_s,
                  "published_in_window": w.published, "publish_rate_hz": w.published / w.window_s,
                  "expected_rate": "on parameter change"}
        return level, message, values


def main(argv=None) -> int:
    return run_node(RunoutReferenceNode, argv)


if __name__ == "__main__":
    sys.exit(main())
