"""Which clock the controller's watchdog follows (the ``watchdog_clock`` parameter), without ROS.

'wall': no sample for ``watchdog_periods`` -> 0 V and fault (a real-time plant).  'none': off.  'plant':
follow the sample publishers' own ``mode`` parameter.  A lock-step plant waits for the controller, so wall
time between two samples is no fault there; the wall-clock watchdog is therefore off only while every sample
publisher says 'lockstep'.  One without the parameter, one that has not answered for ``PLANT_MODE_WAIT_S``
(a lock-step plant's first samples must not trip it), or no publisher at all counts as real time.  The
node asks the publishers (GetParameters) and reports what it saw here; this object only decides.
"""
from __future__ import annotations

__all__ = ["PlantClock", "WATCHDOG_CLOCKS", "PLANT_MODE_WAIT_S"]

WATCHDOG_CLOCKS = ("plant", "wall", "none")
PLANT_MODE_WAIT_S = 1.0    # a new sample publisher has this long to say its mode before it counts as real time


class PlantClock:
    """The wall-clock watchdog's on/off policy for one ``watchdog_clock`` setting.

    Parameters
    ----------
    watchdog_clock : str
        One of ``WATCHDOG_CLOCKS``.

    Raises
    ------
    ValueError
        Any other value (the message names the parameter and the values expected).
    """

    def __init__(self, watchdog_clock: str):
        if watchdog_clock not in WATCHDOG_CLOCKS:
            raise ValueError(f"parameter watchdog_clock = {watchdog_clock!r}: expected one of "
                             f"{', '.join(map(repr, WATCHDOG_CLOCKS))}")
        self.clock = watchdog_clock
        self.modes = {}            # publisher key -> its 'mode' ('unknown' without one), None: not answered
        self._seen_s = {}          # publisher key -> when it was first seen [s, monotonic]
        self.wall_watchdog = watchdog_clock != "none"   # 'plant': on until the plant says lockstep

    @property
    def follows_plant(self) -> bool:
        """'plant': the node looks the sample publishers up and asks them for their mode."""
        return self.clock == "plant"

    def publishers(self, keys, now_s: float) -> set:
        """The sample publishers on the graph now.

        Parameters
        ----------
        keys : iterable of hashable
            One key per publisher (the node uses (namespace, name)).
        now_s : float
            Monotonic time [s].

        Returns
        -------
        set
            The keys that left the graph (the node drops what it keeps for them).
        """
        keys = set(keys)
        gone = set(self.modes) - keys
        if keys != set(self.modes):
            self.modes = {key: self.modes.get(key) for key in keys}
            self._seen_s = {key: self._seen_s.get(key, now_s) for key in keys}
        self.update(now_s)
        return gone

    def unanswered(self) -> list:
        """Publishers whose mode is not known yet (to be asked)."""
        return [key for key, mode in self.modes.items() if mode is None]

    def answered(self, key, mode: str, now_s: float) -> None:
        """A publisher's 'mode' parameter ('' or None: it has none, 'unknown'); a key gone meanwhile is ignored."""
        if key in self.modes:
            self.modes[key] = mode or "unknown"
            self.update(now_s)

    def update(self, now_s: float) -> bool:
        """Re-judge (the waiting time passes); returns ``wall_watchdog``."""
        if self.clock != "plant":
            return self.wall_watchdog
        waiting = lambda key: now_s - self._seen_s[key] < PLANT_MODE_WAIT_S  # noqa: E731
        self.wall_watchdog = not (self.modes and all(
            m == "lockstep" or (m is None and waiting(k)) for k, m in self.modes.items()))
        return self.wall_watchdog
