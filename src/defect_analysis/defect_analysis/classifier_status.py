"""The classifier's status line for /diagnostics ("defect_classifier: classification").

Over the window since the last 1 Hz report: profiles classified against profiles received per second,
skips and the last reason, the busy fraction over the latest profiles.  Levels:
``planer_tools.diagnostics.classifier_level`` (ERROR without a knowledge base, WARN skipped or falling
behind); ERROR while a second driver's samples are refused.  Plain Python, no rclpy.
"""
from __future__ import annotations

from planer_tools import diagnostics as diag

__all__ = ["judge_classifier"]


def judge_classifier(*, window_s: float, totals: tuple[int, int, int], window: tuple[int, int, int], recent,
                     model_loaded: bool, model_problem: str, last_skip_reason: str, source_problems=()):
    """(level, message, key-values); ``totals``/``window``: profiles (received, diagnosed, skipped) since start
    and in the window, ``recent``: (start_s, busy_s) of the latest profiles."""
    received, diagnosed, skipped = totals
    recent = list(recent)
    w = diag.ClassifierWindow(window_s=window_s, received=window[0], classified=window[1], skipped=window[2],
                              duty=diag.duty([t for t, _ in recent], [b for _, b in recent]),
                              model_problem=model_problem, last_skip=last_skip_reason)
    level, message = diag.classifier_level(w)
    for problem in filter(None, source_problems):
        level, message = diag.ERROR, f"{problem}; " + message
    values = {"received": received, "diagnosed": diagnosed, "skipped": skipped,
              "window_s": w.window_s, "received_in_window": w.received, "classified_in_window": w.classified,
              "skipped_in_window": w.skipped, "classified_rate_hz": w.classified / w.window_s,
              "expected_rate_hz": w.received / w.window_s, "busy_fraction": w.duty,
              "last_profile_s": recent[-1][1] if recent else "none",
              "knowledge_base": "loaded" if model_loaded else model_problem,
              "last_skip_reason": last_skip_reason or "none"}
    return level, message, values
