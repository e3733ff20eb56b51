"""The simulator's ground truth at its integration sub-steps: recorded once, read by every back-end.

``TruthLog`` is a ring buffer of the last ``seconds`` of rows (sample index, time, true angle, revolution,
cutterhead height, applied push-pull voltage u = (V_D - V_B) / 2) that ``SimulatorInterface`` fills every
period.  ``records()`` gives them as the evaluators' record (``planer_bringup.evaluation``); ``write`` saves
them as .npz with the driver's counters (``spindle_plant``'s ``truth_log_path``) and ``load_truth`` reads that
file back into the same record.  Pure numpy.
"""
from __future__ import annotations

import json
import os
import tempfile

import numpy as np

from planer_tools.machine_facts import TWO_PI

__all__ = ["TruthLog", "load_truth"]

_RECORD = (("sample_index", "sample_index"), ("time_s", "time_s"), ("angle_rad", "true_angle_rad"),
           ("revolution", "revolution"), ("cutterhead_um", "cutterhead_um"), ("voltage_v", "voltage_v"))


class TruthLog:
    """Ring buffer of the last ``seconds`` of ground truth at the machine's step ``step_s``."""

    FIELDS = ("sample_index", "time_s", "true_angle_rad", "revolution", "cutterhead_um", "voltage_v")

    def __init__(self, seconds: float, step_s: float):
        n = max(1, int(round(seconds / step_s)))
        self.arrays = {f: np.zeros(n, dtype=np.int64 if f in ("sample_index", "revolution") else np.float64)
                       for f in self.FIELDS}
        self._cols = [self.arrays[f] for f in self.FIELDS]
        self.size, self.i, self.full = n, 0, False

    def add(self, sample_index: int, t0_s: float, step_s: float, revolution: int, truth: np.ndarray,
            voltage_v: float) -> None:
        """One period's rows: ``truth`` (n, 2) = (angle from the period's start revolution, cutterhead um)."""
        n = truth.shape[0]
        i = self.i
        if i + n > self.size:                 # wrap: write row by row (rare)
            for j in range(n):
                self.add(sample_index, t0_s + j * step_s, step_s, revolution, truth[j:j + 1], voltage_v)
            return
        si, t, ang, rev, y, v = self._cols
        wraps = truth[:, 0] >= TWO_PI
        si[i:i + n] = sample_index
        t[i:i + n] = t0_s + step_s * np.arange(1, n + 1)
        ang[i:i + n] = truth[:, 0] - TWO_PI * wraps
        rev[i:i + n] = revolution + wraps
        y[i:i + n] = truth[:, 1]
        v[i:i + n] = voltage_v
        self.i = i + n
        if self.i == self.size:
            self.i, self.full = 0, True

    def _ordered(self) -> dict:
        order = np.r_[self.i:self.size, 0:self.i] if self.full else np.arange(self.i)
        return {f: a[order] for f, a in self.arrays.items()}

    def records(self) -> dict:
        """The rows kept, oldest first, as the evaluators' record."""
        return _record(self._ordered())

    def write(self, path: str, deadline: dict) -> None:
        out = self._ordered()
        out["deadline_json"] = np.array(json.dumps(deadline))
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=folder)
        os.close(fd)
        np.savez(tmp, **out)
        os.replace(tmp, path)


def _record(arrays) -> dict:
    return {key: np.asarray(arrays[field], np.int64 if key in ("sample_index", "revolution") else float)
            for key, field in _RECORD}


def load_truth(path: str) -> tuple[dict, dict]:
    """(the record, the driver's deadline counters) from the .npz ``TruthLog.write`` wrote."""
    with np.load(path, allow_pickle=False) as z:
        return _record(z), json.loads(str(z["deadline_json"][()]))
