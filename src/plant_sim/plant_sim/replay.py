"""Recorded sensor logs for the replay driver: CSV in, validated samples out (no ROS).

Format (header required, one row per control period, time strictly increasing):
    time_s,encoder_count,index_seen,eddy_a_um,eddy_b_um,spindle_speed_rpm
`index_seen` is 0/1; encoder counts are 0..1999 and count from the index once it is seen.
Optional columns: feed_position_mm. A bad row is refused with its line number and the reason.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass

REQUIRED = ("time_s", "encoder_count", "index_seen", "eddy_a_um", "eddy_b_um", "spindle_speed_rpm")
COUNTS_PER_REV = 2000


class ReplayLogError(ValueError):
    """The log cannot be replayed; the message names the file, line and what was expected."""


@dataclass(frozen=True, slots=True)
class LoggedSample:
    time_s: float
    encoder_count: int
    index_seen: bool
    eddy_a_um: float
    eddy_b_um: float
    spindle_speed_rpm: float
    revolution: int


def write_log(path, readings) -> None:
    """Write plant readings (anything with the REQUIRED attributes, rpm as `rpm`) as a replay log."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(REQUIRED)
        for r in readings:
            out.writerow([repr(r.time_s), r.encoder_count, int(r.index_seen), repr(r.eddy_a_um),
                          repr(r.eddy_b_um), repr(r.rpm)])


def read_log(path) -> list[LoggedSample]:
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as exc:
        raise ReplayLogError(f"{path}: cannot read ({exc})") from None
    if not rows:
        raise ReplayLogError(f"{path}: empty file; expected a header {','.join(REQUIRED)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ReplayLogError(f"{path}:1: missing column(s) {','.join(missing)}; expected {','.join(REQUIRED)}")
    col = {name: header.index(name) for name in REQUIRED}
    samples, last_t, revolution, last_count = [], -math.inf, 0, None
    for line, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise ReplayLogError(f"{path}:{line}: {len(row)} fields, expected {len(header)}")
        try:
            t = float(row[col["time_s"]])
            count = int(row[col["encoder_count"]])
            index = row[col["index_seen"]].strip() in ("1", "true", "True")
            a, b, rpm = (float(row[col[c]]) for c in ("eddy_a_um", "eddy_b_um", "spindle_speed_rpm"))
        except ValueError as exc:
            raise ReplayLogError(f"{path}:{line}: not a number ({exc})") from None
        if not all(math.isfinite(v) for v in (t, a, b, rpm)):
            raise ReplayLogError(f"{path}:{line}: NaN or inf in a sample; expected finite values")
        if t <= last_t:
            raise ReplayLogError(f"{path}:{line}: time_s {t} not after {last_t}; expected strictly increasing time")
        if not 0 <= count < COUNTS_PER_REV:
            raise ReplayLogError(f"{path}:{line}: encoder_count {count}; expected 0..{COUNTS_PER_REV - 1}")
        if index and last_count is not None and count < last_count:
            revolution += 1   # wrapped past the index
        last_count = count if index else None
        samples.append(LoggedSample(t, count, index, a, b, rpm, revolution if index else 0))
        last_t = t
    if not samples:
        raise ReplayLogError(f"{path}: no samples after the header")
    return samples
