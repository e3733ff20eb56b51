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
