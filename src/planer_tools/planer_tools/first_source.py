"""Two drivers on one domain: keep to the sample stream taken first, refuse the other's samples.

A second ``spindle_plant`` started by mistake publishes /spindle/sample and /feed/sample too; its
samples interleave with the first one's, and a consumer that takes both sees its ``sample_index`` jump
back and forth (dps_pipeline used to crash on it).  rclpy 7.1's MessageInfo carries no publisher gid
(source and reception timestamps and sequence numbers only), so the stream is told apart by its own
fields:

* ``sample_index`` increases from one sample of a stream to the next (by one per control period; a
  FeedSample every ``feed_every_samples``), by at most ``max_index_gap``;
* the publisher's sequence number (``publication_sequence_number``, one per message published, when
  the middleware gives it) advances by at least one and by no more than ``sample_index`` did: a
  driver that skips publishing samples advances the index more, never less.  Only where a message
  is taken with its info (``take_message``): rclpy 7.1's EventsExecutor raises SystemError ("null
  argument to internal routine") on a subscription callback that takes the message info.

A sample that does not continue the stream taken is refused (counted), unless that stream has gone:
its publisher left the graph (one publisher or none left, and nothing from it for 50 ms: the graph can
show a new publisher after its first sample) or sent nothing for ``release_after_s``;
then the new stream is taken (a hand-over, counted).  Two drivers whose streams both continue (the
same index within the gap and in step) cannot be told apart this way: that needs the publisher's gid.
Plain Python, no rclpy (``planer_tools.graph.first_source_subscription`` is the ROS side).
"""
from __future__ import annotations

import math

__all__ = ["FirstSource", "UNKNOWN_SEQUENCE"]

UNKNOWN_SEQUENCE = (0, (1 << 64) - 1)    # rmw: 0 = not set, UINT64_MAX = not supported by the middleware


class FirstSource:
    """The stream of one topic taken first (module docstring)."""

    ALONE_SILENT_S = 0.05     # alone on the graph and silent this long: the stream taken has gone (a restart)

    def __init__(self, topic: str, max_index_gap: int = 1000, release_after_s: float = 1.0):
        if not (isinstance(max_index_gap, int) and max_index_gap >= 1):
            raise ValueError(f"FirstSource({topic}): max_index_gap = {max_index_gap!r}: expected an integer >= 1")
        if not (math.isfinite(release_after_s) and release_after_s > 0):
            raise ValueError(f"FirstSource({topic}): release_after_s = {release_after_s!r}: expected > 0 s")
        self.topic, self.max_gap, self.release_after_s = topic, max_index_gap, float(release_after_s)
        self.index = None                 # the stream's last sample_index (None: none taken yet)
        self.sequence = None              # its publisher's last sequence number (None: unknown)
        self.taken_s = -math.inf          # when its last sample was taken
        self.refused = 0                  # samples of other streams, refused
        self.handovers = 0                # streams taken after the first had gone
        self.publishers: tuple = ()       # who publishes on the topic (the ROS side's names), for the report

    def take(self, sample_index: int, sequence: int | None, now_s: float, publisher_count: int) -> bool:
        """Whether this sample belongs to the stream taken (taking the first, or the next after it went)."""
        k = int(sample_index)
        seq = None if sequence is None or sequence in UNKNOWN_SEQUENCE else int(sequence)
        if self.index is None or self.continues(k, seq):
            return self._take(k, seq, now_s)
        silent_s = now_s - self.taken_s
        if (publisher_count <= 1 and silent_s > self.ALONE_SILENT_S) or silent_s > self.release_after_s:
            self.handovers += 1           # the stream taken has gone: a restarted or replaced driver
            return self._take(k, seq, now_s)
        self.refused += 1
        return False

    def continues(self, sample_index: int, sequence: int | None = None) -> bool:
        """Whether a sample continues the stream taken (no stream yet: False)."""
        if self.index is None:
            return False
        gap = int(sample_index) - self.index
        seq = None if sequence is None or sequence in UNKNOWN_SEQUENCE else int(sequence)
        return 0 < gap <= self.max_gap and (seq is None or self.sequence is None or 0 < seq - self.sequence <= gap)

    def _take(self, k: int, seq: int | None, now_s: float) -> bool:
        self.index, self.sequence, self.taken_s = k, seq, now_s
        return True

    @property
    def problem(self) -> str:
        """The ERROR to report ('' when one publisher is all there is or nothing was refused)."""
        if len(self.publishers) < 2 and not self.refused:
            return ""
        who = ", ".join(self.publishers) if self.publishers else "unknown publishers"
        return (f"{len(self.publishers) or 'several'} publishers on {self.topic} ({who}): a second driver on the "
                f"domain? keeping to the stream taken first (sample_index {self.index}), {self.refused} samples "
                "of another refused")
