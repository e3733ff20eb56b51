"""The machine's two encoders joined on one time base: (table position, absolute spindle angle).

The camera pipeline attributes marks to knives with it and the secondary loop builds its pass
schedule from it.  Both encoders are latched by the same acquisition (one sample_index), so the
join is by sample index, never by arrival time.  Pure numpy, no ROS.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

TWO_PI = 2.0 * math.pi


class EncoderLog:
    """Bounded log of SpindleSample / FeedSample data, joined by sample index."""

    def __init__(self, max_samples: int):
        if not (isinstance(max_samples, int) and max_samples >= 2):
            raise ValueError(f"EncoderLog max_samples = {max_samples!r}: expected an integer >= 2")
        self._spindle = deque(maxlen=max_samples)  # (sample_index, absolute spindle angle rad)
        self._feed = deque(maxlen=max_samples)     # (sample_index, table position mm)
        self.restarts = 0                          # sample index went back: another run, log cleared

    def add_feed(self, sample_index: int, position_mm: float) -> None:
        if self._feed and sample_index <= self._feed[-1][0]:
            if sample_index < self._feed[-1][0]:   # plant restarted: the old log is another run
                self.clear()
                self.restarts += 1
            else:
                return                              # duplicate
        if math.isfinite(position_mm):
            self._feed.append((int(sample_index), float(position_mm)))

    def add_spindle(self, sample_index: int, index_seen: bool, revolution: int, angle_rad: float) -> None:
        """Only samples with an absolute angle (index seen) count; out-of-order ones are dropped."""
        if not index_seen or not math.isfinite(angle_rad):
            return
        if self._spindle and sample_index <= self._spindle[-1][0]:
            return
        self._spindle.append((int(sample_index), TWO_PI * (int(revolution) - 1) + float(angle_rad)))

    def clear(self) -> None:
        self._spindle.clear()
        self._feed.clear()

    def __len__(self) -> int:
        return min(len(self._spindle), len(self._feed))

    def table_and_angle(self):
        """(table_mm strictly increasing, unwrapped spindle angle rad) where both logs overlap, or None."""
        if len(self._spindle) < 2 or len(self._feed) < 2:
            return None
        fi, fp = (np.asarray(v, np.float64) for v in zip(*self._feed))
        si, sa = (np.asarray(v, np.float64) for v in zip(*self._spindle))
        keep = (si >= fi[0]) & (si <= fi[-1])
        table = np.interp(si[keep], fi, fp)
        table, first = np.unique(table, return_index=True)  # strictly increasing (feed stops dropped)
        if table.size < 2:
            return None
        return table, sa[keep][first]
