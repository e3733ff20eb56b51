"""Recorded rosbag2 bags for the replay driver: a bag in, its chosen topics' messages on one clock out (no ROS).

Read with rosbags (a bag directory with ``metadata.yaml``, or one ``.mcap``/``.db3`` storage file); the
messages stay the serialized CDR bytes the bag holds.  The clock: with ``/spindle/sample`` in the bag,
its ``stamp`` (the plant's clock, simulated time in lock-step), and every other message is due with the
newest sample logged before it (in log order; before the first, with the first); else the bag's log time.
Each topic keeps its recorded offered QoS (several publishers: reliable / transient local only if all
offered it); history and depth, which rosbag2 does not learn from the graph, are left to the caller.
A bag that cannot be read (cut off, no metadata, not a bag) or an unknown topic is a BagError naming the
path and what is wrong; so is a bag recorded in planer_msgs' v1 layout (a bare stamp where v2 has a
std_msgs/Header: ``planer_tools.bag.layout_problem``), which is refused, not read.
"""
from __future__ import annotations

import os
import statistics
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.interfaces import MessageDefinitionFormat, QosDurability, QosHistory, QosReliability

from planer_tools.bag import layout_problem

MCAP_MAGIC = b"\x89MCAP"
STORAGE_SUFFIXES = (".mcap", ".db3")
ALL = "all"


class BagError(ValueError):
    """The bag cannot be replayed; the message names the path and what is wrong."""


@dataclass(frozen=True, slots=True)
class TopicQos:
    """What the recording publishers offered; None where the bag does not say."""
    reliable: bool | None
    transient_local: bool | None
    keep_all: bool | None
    depth: int | None


@dataclass(frozen=True, slots=True)
class BagTopic:
    name: str
    msgtype: str        # pkg/msg/Name
    qos: TopicQos
    count: int          # messages of this topic to play


@dataclass(frozen=True, slots=True)
class BagMessage:
    time_s: float       # due on the bag's clock
    topic: str
    data: bytes         # serialized (CDR) as recorded
    counted: bool       # a message of the rate topic (the samples, else every message)


@dataclass(frozen=True)
class Bag:
    path: str
    topics: dict[str, BagTopic]
    messages: list[BagMessage]
    clock: str          # "<topic> stamp" or "log time"
    period_s: float     # median step between counted messages on the clock


def is_bag(path) -> bool:
    """A bag directory or storage file (by suffix or the MCAP magic), not a CSV log."""
    p = Path(path)
    if p.is_dir() or p.suffix in STORAGE_SUFFIXES:
        return True
    try:
        with open(p, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def chosen_topics(wanted, available: list[str], default: tuple[str, ...], path) -> list[str]:
    """The topics to play: ``wanted`` None = the defaults present, ``all`` = every topic, else the list."""
    if wanted is None:
        chosen = [t for t in default if t in available]
        if not chosen:
            raise BagError(f"{path}: none of the driver topics {', '.join(default)} in the bag (it has "
                           f"{', '.join(available) or 'no topics'}); give topics:=all or a list")
        return chosen
    if list(wanted) == [ALL]:
        if not available:
            raise BagError(f"{path}: the bag has no topics")
        return list(available)
    unknown = [t for t in wanted if t not in available]
    if unknown:
        raise BagError(f"{path}: topic {', '.join(unknown)} not in the bag; it has {', '.join(available) or 'none'}")
    return list(dict.fromkeys(wanted))


def merged_qos(profiles) -> TopicQos:
    """One offer for several recorded publishers, as rosbag2's player adapts it."""
    profiles = list(profiles)
    if not profiles:
        return TopicQos(None, None, None, None)
    rel = [q.reliability for q in profiles]
    dur = [q.durability for q in profiles]
    known_rel = all(r in (QosReliability.RELIABLE, QosReliability.BEST_EFFORT) for r in rel)
    known_dur = all(d in (QosDurability.TRANSIENT_LOCAL, QosDurability.VOLATILE) for d in dur)
    hist = {q.history for q in profiles}
    depths = [q.depth for q in profiles if q.depth > 0]
    keep = hist.pop() if len(hist) == 1 else None
    return TopicQos(
        reliable=all(r is QosReliability.RELIABLE for r in rel) if known_rel else None,
        transient_local=all(d is QosDurability.TRANSIENT_LOCAL for d in dur) if known_dur else None,
        keep_all={QosHistory.KEEP_ALL: True, QosHistory.KEEP_LAST: False}.get(keep),
        depth=max(depths) if depths else None)


def _period_s(times: list[float]) -> float:
    steps = [b - a for a, b in zip(times, times[1:]) if b > a]
    return statistics.median(steps) if steps else 1e-3


def read_bag(path, topics=None, *, default_topics: tuple[str, ...], clock_topic: str, stamp_s,
             typestore=None) -> Bag:
    """The chosen topics' messages of the bag at ``path`` on one clock (module docstring).

    ``stamp_s(data)``: the stamp [s] of one serialized clock-topic message.  The caller's deserializer (rclpy's)
    reads what rmw wrote: rosbags' CDR decoder refuses the padding Fast CDR writes after an empty float64
    sequence (SpindleSample without probe oversampling).  ``typestore``: for a bag without embedded
    definitions."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{path}: no such bag (file or directory)")
    if p.is_dir() and not (p / "metadata.yaml").exists():
        raise BagError(f"{path}: not a rosbag2 bag: no metadata.yaml in the directory (give the .mcap file "
                       "itself to read it without)")
    try:
        with AnyReader([p], default_typestore=typestore) as reader:
            available = sorted({c.topic for c in reader.connections})
            chosen = chosen_topics(topics, available, default_topics, path)
            conns = {t: [c for c in reader.connections if c.topic == t] for t in chosen}
            msgtypes = {t: {c.msgtype for c in cs} for t, cs in conns.items()}
            mixed = [t for t, m in msgtypes.items() if len(m) != 1]
            if mixed:
                raise BagError(f"{path}: topic {mixed[0]} recorded with several types "
                               f"{', '.join(sorted(msgtypes[mixed[0]]))}; expected one")
            clock_conns = [c for c in reader.connections if c.topic == clock_topic]
            wanted = [c for cs in conns.values() for c in cs] + [c for c in clock_conns if c.topic not in conns]
            for c in wanted:
                text = c.msgdef.data if c.msgdef.format == MessageDefinitionFormat.MSG else ""
                if problem := layout_problem(path, c.topic, c.msgtype, text):
                    raise BagError(problem)
            rows, clock_s = [], None
            for conn, log_ns, data in reader.messages(connections=wanted):
                if clock_conns and conn.topic == clock_topic:
                    t = stamp_s(data)
                    clock_s = t if clock_s is None else max(clock_s, t)
                    if conn.topic not in conns:
                        continue
                    rows.append((clock_s, conn.topic, bytes(data)))
                else:
                    rows.append((clock_s if clock_conns else log_ns * 1e-9, conn.topic, bytes(data)))
            qos = {t: merged_qos(q for c in cs for q in getattr(c.ext, "offered_qos_profiles", ())) for t, cs in
                   conns.items()}
    except BagError:
        raise
    except Exception as exc:      # rosbags' reader and storage errors, a cut-off file, undecodable data
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise BagError(f"{path}: not a readable rosbag2 bag, cut off or corrupt ({type(exc).__name__}: {text})") \
            from None
    if clock_conns:
        first = next((t for t, _, _ in rows if t is not None), None)
        if first is None:
            raise BagError(f"{path}: no {clock_topic} message to set the clock")
        rows = [(first if t is None else t, topic, data) for t, topic, data in rows]
    if not rows:
        raise BagError(f"{path}: no messages on {', '.join(chosen)}")
    counted_topic = clock_topic if clock_topic in chosen else None
    messages = [BagMessage(t, topic, data, counted_topic is None or topic == counted_topic) for t, topic, data in rows]
    counts = {t: sum(m.topic == t for m in messages) for t in chosen}
    return Bag(path=os.fspath(path),
               topics={t: BagTopic(t, msgtypes[t].pop(), qos[t], counts[t]) for t in chosen},
               messages=messages,
               clock=f"{clock_topic} stamp" if clock_conns else "log time",
               period_s=_period_s([m.time_s for m in messages if m.counted]))
