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
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV

REQUIRED = ("time_s", "encoder_count", "index_seen", "eddy_a_um", "eddy_b_um", "spindle_speed_rpm")
COUNTS_PER_REV = ENCODER_COUNTS_PER_REV
MAX_RPM = 6000.0          # the rig's range (sections 6.2, 6.5.3)
MAX_PROBE_UM = 1000.0     # eddy-current probes read micrometres about their stand-off, far below a millimetre
_FLAGS = {"0": False, "1": True, "false": False, "true": True, "False": False, "True": True}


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
            flag = row[col["index_seen"]].strip()
            if flag not in _FLAGS:
                raise ReplayLogError(f"{path}:{line}: index_seen {flag!r}; expected 0 or 1")
            index = _FLAGS[flag]
            a, b, rpm = (float(row[col[c]]) for c in ("eddy_a_um", "eddy_b_um", "spindle_speed_rpm"))
        except ValueError as exc:
            raise ReplayLogError(f"{path}:{line}: not a number ({exc})") from None
        if not all(math.isfinite(v) for v in (t, a, b, rpm)):
            raise ReplayLogError(f"{path}:{line}: NaN or inf in a sample; expected finite values")
        if t <= last_t:
            raise ReplayLogError(f"{path}:{line}: time_s {t} not after {last_t}; expected strictly increasing time")
        if not 0.0 <= rpm <= MAX_RPM:
            raise ReplayLogError(f"{path}:{line}: spindle_speed_rpm {rpm:g}; expected 0..{MAX_RPM:g} rpm")
        if max(abs(a), abs(b)) > MAX_PROBE_UM:
            raise ReplayLogError(f"{path}:{line}: eddy-current reading {max(abs(a), abs(b)):g} um; expected within "
                                 f"+-{MAX_PROBE_UM:g} um (the probes' range)")
        if samples and samples[-1].index_seen and not index:
            raise ReplayLogError(f"{path}:{line}: index_seen went from 1 to 0; expected it to stay 1 once the "
                                 "index pulse was seen")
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
