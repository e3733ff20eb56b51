"""The camera's status line for /diagnostics ("dps_camera: camera") and the stamp of a triggered frame.

``judge_camera``: OK unconfigured or inactive (saying so); active, WARN on unreadable images or a set-up
that cannot take pairs at the feed speed seen (``camera_setup.check_setup``), and, for the polled sources
(device, folder) only, on a frame rate over the report window off ``fps`` beyond
``diagnostics.RATE_TOLERANCE`` (sim frames follow the feed encoder: their rate is reported, not judged);
ERROR while a second feed driver is refused.  ``trigger_time_s``: a sim frame's time, the feed samples'
times interpolated linearly at its trigger count (held within the two samples).  Plain Python, no rclpy.
"""
from __future__ import annotations

from planer_tools import diagnostics as diag

__all__ = ["judge_camera", "trigger_time_s"]


def judge_camera(source, counters: dict, *, state: str, armed: bool, source_name: str, expected_hz: float,
                 rate_hz: float, feed_problem: str = ""):
    """(level, message, key-values) of the camera; ``source``: the frame source (None: unconfigured),
    ``counters``: the node's, ``rate_hz``: frames per second over the report window."""
    c = counters
    if source is None:
        return diag.OK, "unconfigured (lifecycle): no frame source, no frames", {"lifecycle_state": state, **c}
    judged = armed and source.polled and not source.finished
    rate = {"lifecycle_state": state, "window_frame_rate_hz": rate_hz, "expected_rate_hz": expected_hz,
            "rate_checked": judged}
    values = [(k, str(v)) for k, v in c.items()] + diag.key_values(rate)
    message = (f"{c['frames_published']} frames ({source_name}), {c['frame_rate_hz']} fps, "
               f"{c['triggers_out_of_view']} triggers out of view, {c['unreadable']} unreadable")
    if not armed:
        return diag.OK, f"inactive (lifecycle): no frames; {message}", values
    check = getattr(source, "setup_check", None)
    level = diag.worst(diag.WARN if c["unreadable"] or (check is not None and not check.ok) else diag.OK,
                       diag.rate_level(rate_hz, expected_hz, judged))
    if check is not None and not check.ok:
        message = f"camera set-up cannot take pairs at {check.speed_mm_s:g} mm/s ({check.problems[0]}); " + message
    if judged and diag.rate_problem(rate_hz, expected_hz) is not None:
        message = f"frame rate {rate_hz:.1f} fps, expected {expected_hz:g} fps; " + message
    if feed_problem:
        level, message = diag.ERROR, f"{feed_problem}; " + message
    return level, message, values


def trigger_time_s(count: int, a_counts: int, a_s: float, b_counts: int, b_s: float) -> float:
    """The time of encoder ``count`` between feed samples a and b (count, time); b's if they share a count."""
    if b_counts == a_counts:
        return b_s
    f = (count - a_counts) / (b_counts - a_counts)
    return a_s + min(max(f, 0.0), 1.0) * (b_s - a_s)
