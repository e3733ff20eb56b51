"""The driver's status line for /diagnostics ("spindle_plant: driver"), judged from the core's counters.

Levels: OK unconfigured or inactive (saying so); WARN on clamped, non-finite or refused commands, on
held or zero periods, watchdog trips or skipped samples (a missed deadline the horizon covered costs
nothing), and, in real time only, on a sample rate off ``control_rate_hz`` beyond
``diagnostics.RATE_TOLERANCE`` (lock-step runs at the controller's pace); ERROR for ``hold_s`` after a
command from another sender was refused.  Plain Python, no rclpy.
"""
from __future__ import annotations

from planer_tools import diagnostics as diag

from .driver_core import DriverCore

INTRUSION_HOLD_S = 2.0    # /diagnostics stays at ERROR this long after a refused command [s]


def judge_driver(core: DriverCore | None, *, state: str, ignored_commands: int, rate_hz: float, finished: bool,
                 now_s: float, refusal_s: float, intrusion_s: float, hold_s: float = INTRUSION_HOLD_S):
    """(level, message, key-values) of the driver; ``refusal_s``/``intrusion_s``: monotonic times of the
    latest command the envelope refused and of the latest sender refused."""
    if core is None:
        return diag.OK, "unconfigured (lifecycle): no machine, no samples", {
            "lifecycle_state": state, "ignored_commands": ignored_commands}
    c = core.counters()
    counted = [(k, str(v)) for k, v in c.items()]
    expected_hz = 1.0 / core.period_s
    judged = core.armed and core.mode == "realtime" and not finished
    rate = {"lifecycle_state": state, "ignored_commands": ignored_commands, "sample_rate_hz": rate_hz,
            "expected_rate_hz": expected_hz, "rate_checked": judged}
    message = (f"{c['clamped_commands']} commands clamped to +-{core.hw.voltage_limit_v:g} V, "
               f"{c['nonfinite_commands']} non-finite, {c['missed']} missed ({core.mode}): periods {c['fresh']} "
               f"fresh, {c['predicted']} predicted, {c['held']} held, {c['zero']} zero, "
               f"{c['driver_watchdog_trips']} watchdog trips; samples {c['late']} late, {c['skipped']} skipped; "
               f"{rate_hz:.0f} samples/s")
    if not core.armed:
        return diag.OK, (f"inactive (lifecycle): 0 V whatever the commands ({ignored_commands} ignored); "
                         + message), diag.key_values(rate) + counted
    unsafe = c["held"] + c["driver_watchdog_trips"] + c["skipped"]
    bad = c["clamped_commands"] + c["nonfinite_commands"] + c["horizons_refused"]
    level = diag.worst(diag.WARN if bad or unsafe else diag.OK, diag.rate_level(rate_hz, expected_hz, judged))
    if now_s - refusal_s < hold_s:
        message = (f"refused from {c['commander']}: {core.buffer.last_refusal} ({c['horizons_refused']} horizons, "
                   f"{c['commands_refused']} commands refused); " + message)
    if level == diag.WARN and (problem := judged and diag.rate_problem(rate_hz, expected_hz)):
        message = f"{problem}; " + message
    lock = core.lock
    if now_s - intrusion_s < hold_s:
        level = diag.ERROR
        others = ", ".join(f"{n} ({k})" for n, k in sorted(lock.refused.items()))
        message = f"commands from other senders refused: {others}; obeying {c['commander']}; " + message
    refused = [(f"refused_from {n}", str(k)) for n, k in sorted(lock.refused.items())]
    return level, message, counted + diag.key_values(rate) + refused
