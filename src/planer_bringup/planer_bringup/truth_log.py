"""Reading the plant's ground-truth log: the ``.npz`` that ``spindle_plant`` writes on cleanup.

One reader for the graph scenarios (``machine_graph``) and the real-time runs (``realtime``): record
arrays per machine step (sample index, time, true angle, revolution, cutterhead height, voltage) and
the driver's deadline counters.  Pure numpy.
"""
from __future__ import annotations

import json

import numpy as np

__all__ = ["load_truth"]


def load_truth(path: str) -> tuple[dict, dict]:
    """(record arrays with ``sample_index``, the plant's deadline counters) from the plant's .npz."""
    with np.load(path, allow_pickle=False) as z:
        rec = {"sample_index": np.asarray(z["sample_index"], np.int64), "time_s": np.asarray(z["time_s"], float),
               "angle_rad": np.asarray(z["true_angle_rad"], float),
               "revolution": np.asarray(z["revolution"], np.int64),
               "cutterhead_um": np.asarray(z["cutterhead_um"], float),
               "voltage_v": np.asarray(z["voltage_v"], float)}
        deadline = json.loads(str(z["deadline_json"][()]))
    return rec, deadline
