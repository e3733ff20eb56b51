"""Progress of long commands on stderr: the one place every caller goes through (no rclpy here).

``phase(label, total, enabled)`` is a context manager for one phase of a run (an identification sweep,
a settle, a measurement, a cut...); it yields a :class:`Phase` to feed with ``update(n)`` or ``set(n)``.

- stderr is a terminal: one tqdm line per phase, updated in place (carriage returns); it stays as the
  phase's single final line.
- stderr is not a terminal (a pipe, a log file): nothing while the phase runs, then one summary line,
  ``"<label>: <n> <unit> in <t> s"`` (``"<label> in <t> s"`` for a phase without a count), e.g.
  ``tracking 3000 rpm settle: 2500 periods in 1.2 s``.  A phase left by an exception prints no summary
  (the error says what happened).
- ``enabled=False`` (``--quiet``): nothing.

The terminal test is ``sys.stderr.isatty()``; ``PLANER_PROGRESS=bar|summary|off`` (``auto``: the test)
overrides it for the whole process, and the ``mode`` argument overrides both (tests).
``say(text, enabled)`` writes a one-off line (above a live bar on a terminal).
"""
from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from functools import lru_cache

ENV = "PLANER_PROGRESS"
MODES = ("bar", "summary", "off")

_live: list = []      # the tqdm bars now on the terminal (say() writes above them)


def mode(enabled: bool = True, stream=None, override: str | None = None) -> str:
    """'bar', 'summary' or 'off' for ``stream`` (default sys.stderr)."""
    if not enabled:
        return "off"
    chosen = override or os.environ.get(ENV, "auto").strip().lower() or "auto"
    if chosen in MODES:
        return chosen
    if chosen != "auto":
        raise ValueError(f"{ENV}={chosen!r}: one of auto, {', '.join(MODES)}")
    stream = sys.stderr if stream is None else stream
    try:
        return "bar" if stream.isatty() else "summary"
    except (AttributeError, ValueError):     # no isatty, or a closed stream
        return "summary"


@lru_cache(maxsize=None)
def _tqdm_class():
    from tqdm import tqdm

    class _Bar(tqdm):
        monitor_interval = 0      # no monitor thread: the bars are refreshed by update() alone
    return _Bar


class Phase:
    """One phase: counts what ``update``/``set`` report; draws a bar or writes a summary."""

    def __init__(self, label: str, total: int | None, unit: str, how: str, stream):
        self.label, self.total, self.unit, self.mode, self.stream = label, total, unit, how, stream
        self.n = 0
        self.extra = ""
        self.started = time.monotonic()
        self._bar = None
        if how == "bar":
            cls = _tqdm_class()
            if total is None:
                self._bar = cls(total=None, desc=label, file=stream, leave=True, dynamic_ncols=True,
                                bar_format="{desc} ({elapsed}){postfix}")
            else:
                self._bar = cls(total=total, desc=label, unit=" " + unit, file=stream, leave=True,
                                dynamic_ncols=True)
            _live.append(self._bar)

    @property
    def live(self) -> bool:
        """True when per-step updates are drawn (a terminal); callers may skip counting otherwise."""
        return self._bar is not None

    def update(self, n: int = 1) -> None:
        self.set(self.n + n)

    def set(self, n: int) -> None:
        """The count so far (absolute)."""
        n = int(n)
        if self._bar is not None and n != self.n:
            self._bar.update(n - self.n)
        self.n = n

    def postfix(self, text: str) -> None:
        """A short status after the count (on the bar; in brackets after the summary)."""
        self.extra = str(text)
        if self._bar is not None:
            self._bar.set_postfix_str(self.extra)

    def close(self, ok: bool = True) -> None:
        elapsed = time.monotonic() - self.started
        if self._bar is not None:
            bar, self._bar = self._bar, None
            if ok:
                if bar.total is None:
                    bar.bar_format = "{desc} in {elapsed_s:.1f} s{postfix}"
                elif bar.n < bar.total:       # finished early (e.g. a cut that has its profile)
                    bar.total = bar.n
            bar.close()
            if bar in _live:
                _live.remove(bar)
        elif self.mode == "summary" and ok:
            what = self.label if self.total is None and self.n == 0 else f"{self.label}: {self.n} {self.unit}"
            tail = f" ({self.extra})" if self.extra else ""
            print(f"{what} in {elapsed:.1f} s{tail}", file=self.stream, flush=True)
        self.mode = "closed"


@contextmanager
def phase(label: str, total: int | None = None, enabled: bool = True, unit: str = "periods", stream=None,
          mode_override: str | None = None):
    """One phase of a run; yields a :class:`Phase` (see the module docstring)."""
    stream = sys.stderr if stream is None else stream
    p = Phase(label, total, unit, mode(enabled, stream, mode_override), stream)
    try:
        yield p
    except BaseException:
        p.close(ok=False)
        raise
    p.close(ok=True)


def say(text: str, enabled: bool = True, stream=None) -> None:
    """A one-off progress line (nothing when not enabled); above the live bar on a terminal."""
    if not enabled:
        return
    stream = sys.stderr if stream is None else stream
    if _live:
        _live[-1].write(text, file=stream)
    else:
        print(text, file=stream, flush=True)
