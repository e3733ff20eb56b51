"""The machine's two encoders joined on one time base: (table position, absolute spindle angle).

The camera pipeline attributes marks to knives with it and the secondary loop builds its pass
schedule from it.  Both encoders are latched by the same acquisition (one sample_index), so the
join is by sample index, never by arrival time.  Pure numpy, no ROS.
"""
from __future__ import annotations

import math
import numpy as np
from planer_tools.machine_facts import TWO_PI



class _Ring:
    """Fixed-size ring of (sample_index, value): appends are O(1), reading it out is one copy."""

    def __init__(self, size: int):
        self.index = np.zeros(size, np.int64)
        self.value = np.zeros(size, np.float64)
        self.count = 0
        self._head = 0

    def append(self, index: int, value: float) -> None:
        self.index[self._head] = index
        self.value[self._head] = value
        self._head = (self._head + 1) % self.index.size
        self.count = min(self.count + 1, self.index.size)

    def last_index(self):
        return int(self.index[self._head - 1]) if self.count else None

    def arrays(self):
        if self.count < self.index.size:
            return self.index[:self.count].astype(np.float64), self.value[:self.count].copy()
        order = np.r_[self._head:self.index.size, 0:self._head]
        return self.index[order].astype(np.float64), self.value[order]

    def clear(self) -> None:
        self.count = self._head = 0


class EncoderLog:
    """Bounded log of SpindleSample / FeedSample data, joined by sample index."""

    def __init__(self, max_samples: int):
        if not (isinstance(max_samples, int) and max_samples >= 2):
            raise ValueError(f"EncoderLog max_samples = {max_samples!r}: expected an integer >= 2")
        self._spindle = _Ring(max_samples)   # (sample_index, absolute spindle angle rad)
        self._feed = _Ring(max_samples)      # (sample_index, table position mm)
        self.restarts = 0                    # sample index went back: another run, log cleared

    def add_feed(self, sample_index: int, position_mm: float) -> None:
        last = self._feed.last_index()
        if last is not None and sample_index <= last:
            if sample_index < last:          # plant restarted: the old log is another run
                self.clear()
                self.restarts += 1
            else:
                return                       # duplicate
        if math.isfinite(position_mm):
            self._feed.append(int(sample_index), float(position_mm))

    def add_spindle(self, sample_index: int, index_seen: bool, revolution: int, angle_rad: float) -> None:
        """Only samples with an absolute angle (index seen) count; out-of-order ones are dropped."""
        if not index_seen or not math.isfinite(angle_rad):
            return
        last = self._spindle.last_index()
        if last is not None and sample_index <= last:
            return
        self._spindle.append(int(sample_index), TWO_PI * (int(revolution) - 1) + float(angle_rad))

    def clear(self) -> None:
        self._spindle.clear()
        self._feed.clear()

    def __len__(self) -> int:
        return min(self._spindle.count, self._feed.count)

    def table_and_angle(self):
        """(table_mm strictly increasing, unwrapped spindle angle rad) where both logs overlap, or None."""
        if self._spindle.count < 2 or self._feed.count < 2:
            return None
        fi, fp = self._feed.arrays()
        si, sa = self._spindle.arrays()
        keep = (si >= fi[0]) & (si <= fi[-1])
        table, angle = np.interp(si[keep], fi, fp), sa[keep]
        # in time order, only where the table moved forward past every earlier position: stops and the
        # table's small back-steps (its position loop settling) dropped, so both columns strictly increase
        ahead = np.r_[True, table[1:] > np.maximum.accumulate(table)[:-1]]
        table, angle = table[ahead], angle[ahead]
        if table.size < 2:
            return None
        return table, angle
