"""How busy the host was during a real-time run: the kernel's CPU pressure (PSI) over the run.

``/proc/pressure/cpu``'s ``some total`` is the time [us] during which at least one runnable task waited for a
CPU; its growth over a run divided by the run's wall time is the share of the run during which the cores were
oversubscribed (0 % on an idle host, about 100 % beside a CPU hog on every core).  A real-time figure comes
with it so that a bad run can be told from a busy host.  Linux only (kernel >= 4.20 with PSI); elsewhere the
figure is None.
"""
from __future__ import annotations

import os
import time

__all__ = ["CpuPressure"]

PSI_CPU = "/proc/pressure/cpu"


def _some_total_us(path: str = PSI_CPU) -> int | None:
    try:
        with open(path, encoding="ascii") as f:
            for line in f:
                if line.startswith("some "):
                    return int(line.rsplit("total=", 1)[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


class CpuPressure:
    """Context manager: ``with CpuPressure() as p: ...``, then ``p.result()``."""

    def __init__(self, path: str = PSI_CPU):
        self._path = path
        self._start = self._end = None

    def __enter__(self) -> "CpuPressure":
        self._start = (time.monotonic(), _some_total_us(self._path))
        return self

    def __exit__(self, *exc) -> None:
        self._end = (time.monotonic(), _some_total_us(self._path))

    def result(self) -> dict:
        """``cpu_pressure_some_pct`` (None without PSI), ``load_average_1min``, ``cores``, ``wall_s``."""
        (t0, s0), (t1, s1) = self._start, self._end or (time.monotonic(), _some_total_us(self._path))
        wall = max(t1 - t0, 1e-9)
        pct = None if s0 is None or s1 is None else round(100.0 * (s1 - s0) * 1e-6 / wall, 1)
        return {"cpu_pressure_some_pct": pct, "load_average_1min": round(os.getloadavg()[0], 2),
                "cores": os.cpu_count(), "wall_s": round(wall, 3)}
