"""/diagnostics conventions and level rules as plain functions (no ROS: testable without a graph).

The conventions are diagnostic_updater's: a diagnostic_msgs/DiagnosticArray on /diagnostics, each
status named ``"<node>: <task>"``, ``hardware_id`` set, one of the levels below, key/values as strings.
The levels are DiagnosticStatus's byte values (OK 0, WARN 1, ERROR 2, STALE 3).

Controller rules (:func:`controller_level`, reported by lqg_controller at 1 Hz and at once on a fault):
- ERROR: the controller is in fault (0 V); the message leads with the fault's reason.
- STALE: no sample in the last second (``STALE_AFTER_S``) and no fault: nothing to judge the loop by.
- WARN: over the last second a voltage limit acted (saturation), samples were invalid but ridden
  through (dropouts), other nodes publish on the command topic, or the sample rate is off the
  expected 1 / control period by more than ``RATE_TOLERANCE`` (real time only: a lock-step plant
  waits for the controller, so its rate says nothing about the loop).
- OK otherwise (idle without a model, identifying, tracking).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3
# The spindle the driver drives and the controller commands: both report under this one hardware id, so an
# aggregator (config/diagnostics.yaml) and an operator see the device's driver and controller together.
SPINDLE_HARDWARE_ID = "active-spindle"
LEVEL_WORDS = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
STALE_AFTER_S = 1.0      # no sample for this long: the controller's diagnostic is STALE
RATE_TOLERANCE = 0.10    # a real-time sample rate off the expected one by more than this fraction warns


def level_word(level: int) -> str:
    """'OK', 'WARN', 'ERROR', 'STALE'; an unknown byte as 'LEVEL<n>'."""
    level = int.from_bytes(level, "little") if isinstance(level, (bytes, bytearray)) else int(level)
    return LEVEL_WORDS.get(level, f"LEVEL{level}")


def status_name(node: str, task: str) -> str:
    """diagnostic_updater's status name: ``"<node>: <task>"`` (the node's short name)."""
    return f"{node.rsplit('/', 1)[-1]}: {task}"


def worst(*levels: int) -> int:
    """The most severe of the levels (STALE counts above ERROR, as diagnostic_aggregator does)."""
    return max(levels, default=OK)


def key_values(values: dict) -> list[tuple[str, str]]:
    """(key, value) string pairs in the dict's order: floats short, booleans lower case."""
    def text(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return f"{v:.6g}"
        if isinstance(v, (list, tuple)):
            return ", ".join(map(str, v)) or "none"
        return str(v)
    return [(str(k), text(v)) for k, v in values.items()]


@dataclass(frozen=True)
class ControllerWindow:
    """What the controller saw over the last report window (counts are increments over it).

    ``since_sample_s``: seconds since the newest sample arrived (None = none yet).  ``rate_checked``:
    the sample rate is compared with ``expected_rate_hz`` (real time; a lock-step plant sets its own pace).
    """

    mode: str                     # 'idle', 'identifying', 'tracking', 'fault'
    fault_reason: str = ""
    window_s: float = 1.0
    samples: int = 0
    since_sample_s: float | None = None
    expected_rate_hz: float = 1000.0
    rate_checked: bool = True
    saturations: int = 0
    dropouts: int = 0
    rivals: tuple = field(default=())

    @property
    def rate_hz(self) -> float:
        return self.samples / self.window_s if self.window_s > 0 else 0.0


def rate_problem(rate_hz: float, expected_hz: float, tolerance: float = RATE_TOLERANCE) -> str | None:
    """Why a measured sample rate is off the expected one (by more than ``tolerance``), or None."""
    if expected_hz <= 0 or not math.isfinite(rate_hz):
        return None
    if abs(rate_hz - expected_hz) > tolerance * expected_hz:
        return f"sample rate {rate_hz:.0f} Hz, expected {expected_hz:.0f} Hz"
    return None


def controller_level(w: ControllerWindow, stale_after_s: float = STALE_AFTER_S) -> tuple[int, str]:
    """(level, message) of the controller's diagnostic, by the rules in the module docstring."""
    if w.since_sample_s is None:
        silent = "no sample yet"
    elif w.since_sample_s > stale_after_s:
        silent = f"no sample for {w.since_sample_s:.1f} s"
    else:
        silent = None
    if w.mode == "fault":
        reason = w.fault_reason or "fault"
        return ERROR, f"fault, 0 V: {reason}" + (f"; {silent}" if silent else "")
    if silent:
        return STALE, f"{w.mode}: {silent}"
    warnings = []
    if w.saturations:
        warnings.append(f"saturating: {w.saturations} limited commands in the last {w.window_s:.1f} s")
    if w.dropouts:
        warnings.append(f"{w.dropouts} invalid samples ridden through in the last {w.window_s:.1f} s")
    if w.rivals:
        warnings.append(f"other publishers on the command topic: {', '.join(w.rivals)}")
    if w.rate_checked and (problem := rate_problem(w.rate_hz, w.expected_rate_hz)):
        warnings.append(problem)
    if warnings:
        return WARN, f"{w.mode}: " + "; ".join(warnings)
    return OK, f"{w.mode}: {w.rate_hz:.0f} samples/s"


# --- reading /diagnostics (planer-diagnostics) ---
@dataclass
class Latest:
    """The newest status seen under one name."""

    name: str
    level: int
    message: str
    hardware_id: str = ""
    received_s: float = 0.0      # monotonic time it arrived


def remember(latest: dict, name: str, level, message: str, hardware_id: str, now_s: float) -> None:
    """Keep the newest status per name in ``latest`` (name -> Latest)."""
    lvl = int.from_bytes(level, "little") if isinstance(level, (bytes, bytearray)) else int(level)
    latest[name] = Latest(name, lvl, message, hardware_id, now_s)


def table_lines(latest: dict, now_s: float | None = None, stale_after_s: float | None = None) -> list[str]:
    """One line per status name, sorted: name, level word, message.  With ``now_s`` and
    ``stale_after_s``, a status not renewed for that long shows as STALE (its last word in the message)."""
    rows = []
    for name in sorted(latest):
        s = latest[name]
        word, message = level_word(s.level), s.message
        if now_s is not None and stale_after_s is not None and now_s - s.received_s > stale_after_s:
            message = f"no update for {now_s - s.received_s:.0f} s (last: {word}, {message})"
            word = "STALE"
        rows.append((name, word, message))
    width = max([len(r[0]) for r in rows] + [4])
    return [f"{name:<{width}}  {word:<5}  {message}" for name, word, message in rows]


# --- loop rates (drivers, cameras) ---
def rate_level(measured_hz: float, expected_hz: float, judge: bool, tolerance: float = RATE_TOLERANCE) -> int:
    """WARN when ``judge`` and the measured loop rate is off the expected one by more than ``tolerance``
    (a fraction), else OK; a rate not judged (lock-step, triggered frames) is only reported."""
    if judge and rate_problem(measured_hz, expected_hz, tolerance) is not None:
        return WARN
    return OK


# --- node loops: dps_pipeline, defect_classifier, runout_corrector, runout_reference ---
# Each judges one report window (counts are increments over it).  ERROR: the node cannot do its job;
# STALE: nothing to judge; WARN: degraded (input lost, skipped or refused; falling behind); OK otherwise.
FRAMES_STALE_AFTER_S = 3.0   # frames had, none for this long: the pipeline's diagnostic is STALE
DIVERGING_PASSES = 3         # the corrector's estimate growing over this many applied passes: diverging


def throughput_problem(done: int, arrived: int, what: str, slack: int = 0,
                       tolerance: float = RATE_TOLERANCE) -> str | None:
    """Why fewer were handled than arrived (by more than ``tolerance`` of them, plus ``slack``), or None."""
    if arrived > 0 and done + slack < (1.0 - tolerance) * arrived:
        return f"{what}: {done} of {arrived}"
    return None


def busy_problem(busy_s: float, window_s: float, tolerance: float = RATE_TOLERANCE) -> str | None:
    """Falling behind: the callbacks took more than 1 - ``tolerance`` of the window (the queue grows)."""
    if window_s > 0 and busy_s > (1.0 - tolerance) * window_s:
        return f"busy {100.0 * busy_s / window_s:.0f} % of the time: falling behind"
    return None


@dataclass(frozen=True)
class PipelineWindow:
    """dps_pipeline over a window: ``frames`` arrived, ``lost`` (frame_index gaps), ``skipped`` (any reason,
    the partnerless first frame of a run included), ``pairs`` measured; ``since_frame_s`` None = none yet."""

    window_s: float = 1.0
    frames: int = 0
    lost: int = 0
    skipped: int = 0
    pairs: int = 0
    busy_s: float = 0.0
    since_frame_s: float | None = None
    last_skip: str = ""

    @property
    def arrival_rate_hz(self) -> float:
        """Frames per second the camera sent (arrived + lost): the rate the pipeline must keep."""
        return (self.frames + self.lost) / self.window_s if self.window_s > 0 else 0.0

    @property
    def used_rate_hz(self) -> float:
        return (self.frames - self.skipped) / self.window_s if self.window_s > 0 else 0.0


def pipeline_level(w: PipelineWindow, stale_after_s: float = FRAMES_STALE_AFTER_S) -> tuple[int, str]:
    """ERROR: every frame of the window skipped (at least 2); STALE: no frame for ``stale_after_s`` after
    having had some; WARN: frames lost, skipped or used fewer than sent by more than RATE_TOLERANCE, or busy."""
    if w.since_frame_s is None:
        return OK, "waiting for frames"
    if w.frames >= 2 and w.skipped >= w.frames:
        return ERROR, f"every frame skipped: {w.skipped} of {w.frames} (last: {w.last_skip or 'none'})"
    if w.frames == 0 and w.since_frame_s > stale_after_s:
        return STALE, f"no frame for {w.since_frame_s:.1f} s"
    warnings = []
    if w.lost:
        warnings.append(f"{w.lost} frames lost (frame_index gaps)")
    if problem := throughput_problem(w.frames - w.skipped, w.frames + w.lost, "frames used", slack=1):
        warnings.append(f"{problem} (last skip: {w.last_skip or 'none'})")
    if problem := busy_problem(w.busy_s, w.window_s):
        warnings.append(problem)
    rate = f"{w.used_rate_hz:.1f} of {w.arrival_rate_hz:.1f} frames/s used, {w.pairs} pairs"
    return (WARN, "; ".join(warnings) + f"; {rate}") if warnings else (OK, rate)


@dataclass(frozen=True)
class ClassifierWindow:
    """defect_classifier over a window: profiles of its source ``received``, ``classified``, ``skipped``;
    ``duty``: the fraction of time it was busy over the last few profiles (a profile takes seconds, longer
    than a window); ``model_problem``: why there is no knowledge base ("" = loaded)."""

    window_s: float = 1.0
    received: int = 0
    classified: int = 0
    skipped: int = 0
    duty: float = 0.0
    model_problem: str = ""
    last_skip: str = ""


def classifier_level(w: ClassifierWindow) -> tuple[int, str]:
    """ERROR: no knowledge base; WARN: profiles classified fewer than received by more than RATE_TOLERANCE
    (skipped), or profiles arriving while it is busy (falling behind); OK otherwise."""
    rate = f"{w.classified} of {w.received} profiles classified in {w.window_s:.1f} s"
    if w.model_problem:
        return ERROR, f"no knowledge base: {w.model_problem}"
    warnings = []
    if problem := throughput_problem(w.classified, w.received, "profiles classified"):
        warnings.append(f"{problem} (last skip: {w.last_skip or 'none'})")
    if w.received and (problem := busy_problem(w.duty, 1.0)):
        warnings.append(problem)
    return (WARN, "; ".join(warnings)) if warnings else (OK, rate)


def duty(starts_s, busy_s) -> float:
    """Fraction of time busy from the first start to the last (``busy_s`` of all but the last; 0 if < 2):
    1 when each profile waited for the one before (a backlog)."""
    span = starts_s[-1] - starts_s[0] if len(starts_s) >= 2 else 0.0
    return sum(busy_s[:len(starts_s) - 1]) / span if span > 0 else 0.0


def diverging(estimates_um, passes: int = DIVERGING_PASSES, converged_um: float = 0.0) -> bool:
    """The largest |estimate| of the last ``passes`` applied passes (oldest first) grew each time, beyond
    ``converged_um``: the loop makes the run-out worse."""
    e = [float(v) for v in estimates_um][-passes:]
    return len(e) == passes >= 2 and e[-1] > converged_um and all(b > a for a, b in zip(e, e[1:]))


@dataclass(frozen=True)
class CorrectorWindow:
    """runout_corrector over a window: SurfaceQuality ``qualities`` received and ``qualities_ignored``,
    ``references_ignored``, ``estimates_failed``, ``refused`` (gate), ``passes``; ``has_reference``: it holds
    one to correct; ``estimates_um``: the largest |estimate| of the recent applied passes (oldest first)."""

    phase: str
    window_s: float = 1.0
    qualities: int = 0
    qualities_ignored: int = 0
    references_ignored: int = 0
    estimates_failed: int = 0
    refused: int = 0
    passes: int = 0
    has_reference: bool = False
    estimates_um: tuple = ()
    converged_um: float = 0.1
    last_reason: str = ""


def corrector_level(w: CorrectorWindow) -> tuple[int, str]:
    """ERROR: diverging (:func:`diverging`), or no usable reference after one was ignored; WARN: in the
    window a reference or a quality message ignored, an estimate failed or refused by the gate, or
    qualities used fewer than received by more than RATE_TOLERANCE; OK otherwise."""
    if diverging(w.estimates_um, converged_um=w.converged_um):
        peaks = ", ".join(f"{v:.2f}" for v in w.estimates_um[-DIVERGING_PASSES:])
        return ERROR, f"diverging: largest |estimate| {peaks} um over the last {DIVERGING_PASSES} passes"
    if not w.has_reference and w.references_ignored:
        return ERROR, f"no usable reference: {w.last_reason}"
    warnings = [f"{n} {what} in the window" for n, what in (
        (w.references_ignored, "references ignored"), (w.qualities_ignored, "quality messages ignored"),
        (w.estimates_failed, "estimates failed"), (w.refused, "estimates refused by the gate")) if n]
    if warnings:
        return WARN, "; ".join(warnings) + (f" (last: {w.last_reason})" if w.last_reason else "")
    return OK, f"{w.phase}: {w.passes} passes, {w.qualities} quality messages in {w.window_s:.1f} s"


@dataclass(frozen=True)
class ReferenceWindow:
    """runout_reference: its ``revision`` on the topic, ``published`` in the window; ``refusal``: why the
    newest parameter change was refused ("" = it was applied)."""

    revision: int
    window_s: float = 1.0
    published: int = 0
    refusal: str = ""


def reference_level(w: ReferenceWindow) -> tuple[int, str]:
    """WARN while the newest parameter change is refused (the topic keeps the previous revision); else OK."""
    if w.refusal:
        return WARN, f"parameter change refused, revision {w.revision} stays: {w.refusal}"
    return OK, f"revision {w.revision} published ({w.published} in {w.window_s:.1f} s)"
