"""Recording core: serialized messages into a rosbag2 bag (MCAP storage, version 9 as Jazzy writes it).

No rclpy here.  The bytes a raw subscription hands over are written as they are (no deserialise and
re-serialise), incrementally: rosbags' MCAP writer flushes a chunk every MiB, so memory stays bounded.
Each topic's connection carries the QoS its publishers offered (``offered_qos_profiles`` in
``metadata.yaml`` and in the MCAP channel, as rosbag2 writes them, so ``ros2 bag play`` offers the same)
and the ``ros2msg`` definition from :mod:`planer_tools.msg_types`.  On close rosbags writes
``metadata.yaml``.  Loss is told by ``sample_index``: the recorder decodes that one field of each
``/spindle/sample`` from the CDR bytes, walking the message's definition up to it (the header before it
has a string of any length), and counts the gaps.

Message layouts: planer_msgs v2 puts ``std_msgs/Header header`` first in every stamped message, where v1
had a bare ``builtin_interfaces/Time stamp``.  :func:`layout_problem` tells a v1 recording from its
embedded definition; readers refuse it (one line naming the layout) rather than misread its bytes.
"""
import functools
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Nodetype, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer

from planer_tools import msg_types

ROSBAG2_VERSION = 9                   # Jazzy's metadata version
INDEXED_TOPIC = "/spindle/sample"
INDEXED_TYPE = "planer_msgs/msg/SpindleSample"
_CDR_HEADER_BYTES = 4                 # encapsulation: 0x00 0x01 = CDR little endian, 0x00 0x00 = big endian
# The planer_msgs messages that carry a std_msgs/Header first since layout v2 (a bare stamp in v1).
STAMPED_TYPES = ("planer_msgs/msg/SpindleSample", "planer_msgs/msg/FeedSample", "planer_msgs/msg/ActuatorCommand",
                 "planer_msgs/msg/ControllerStatus", "planer_msgs/msg/RunoutReference")
LAYOUT = "planer_msgs v2 (std_msgs/Header header first)"
OLD_LAYOUT = "planer_msgs v1 (a bare builtin_interfaces/Time stamp, no header)"
_PRIMITIVES = {"bool": "?", "byte": "B", "char": "B", "int8": "b", "uint8": "B", "int16": "h", "uint16": "H",
               "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q", "float32": "f", "float64": "d"}


def out_dir_problem(path: str) -> str | None:
    """Why a bag cannot be written at ``path`` (a file, a non-empty folder, a missing or read-only
    parent), or None.  An empty existing folder is accepted (the bag is written into it)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        return f"OUT_DIR {path}: is a file; expected a new or empty folder"
    if p.is_dir():
        if any(p.iterdir()):
            return f"OUT_DIR {path}: exists and is not empty; expected a new or empty folder"
        parent = p
    else:
        parent = p.absolute().parent
        if not parent.is_dir():
            return f"OUT_DIR {path}: folder {parent} does not exist"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"OUT_DIR {path}: folder {parent} is not writable"
    return None


def _time(ns: int) -> QosTime:
    return QosTime(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)


def qos_from_policies(history: int, depth: int, reliability: int, durability: int, deadline_ns: int,
                      lifespan_ns: int, liveliness: int, liveliness_lease_ns: int,
                      avoid_ros_namespace_conventions: bool = False) -> Qos:
    """rosbags Qos from the rmw policy numbers (rclpy's enums have the same values) and durations in ns
    (rmw's infinite, 2**63-1 ns, becomes 9223372036 s 854775807 ns, as rosbag2 writes it)."""
    return Qos(QosHistory(int(history)), int(depth), QosReliability(int(reliability)), QosDurability(int(durability)),
               _time(deadline_ns), _time(lifespan_ns), QosLiveliness(int(liveliness)), _time(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))


@dataclass(frozen=True)
class SubscriptionQos:
    reliable: bool
    transient_local: bool
    depth: int


LARGE_TYPES = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/PointCloud2",
               "planer_msgs/msg/PhotometricFrame"}
LARGE_DEPTH = 64                      # megabyte messages: a stall of 64 of them, not gigabytes of queue


def subscription_qos(offered: list[Qos], msgtype: str, depth: int) -> SubscriptionQos:
    """A QoS compatible with every offered one: reliable only if all publishers are, transient-local only if
    all are (then the latched history arrives too).  ``depth`` is the reader queue that must hold a stall
    (1 kHz streams); large image types get :data:`LARGE_DEPTH` at most."""
    reliable = bool(offered) and all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    if latched:       # keep the whole latched history the publishers hold
        depth = max(depth, max(q.depth for q in offered))
    if msgtype_of(msgtype) in LARGE_TYPES:
        depth = min(depth, LARGE_DEPTH)
    return SubscriptionQos(reliable, latched, int(depth))


def msgtype_of(graph_type: str) -> str:
    return msg_types.normalized(graph_type)


def _plan(msgtype: str, target: str | None, store) -> list:
    """The reads that reach ``target`` (``a.b`` inside a nested message; None = the whole message) in
    ``msgtype``'s CDR: ("s",) for a string, (struct code, size) for a primitive, the target's read last.
    Primitives, strings and nested messages; a sequence or array before the target is a ValueError."""
    plan = []
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        if kind == Nodetype.NAME and target and target.startswith(name + "."):
            return plan + _plan(detail, target[len(name) + 1:], store)
        if kind == Nodetype.NAME:
            plan += _plan(detail, None, store)
        elif kind == Nodetype.BASE and detail[0] == "string":
            plan.append(("s",))
        elif kind == Nodetype.BASE and detail[0] in _PRIMITIVES:
            code = _PRIMITIVES[detail[0]]
            plan.append((code, struct.calcsize(code)))
        else:
            raise ValueError(f"{msgtype}.{name}: cannot decode a {kind.name.lower()} field before {target}")
        if name == target:
            return plan
    if target is not None:
        raise ValueError(f"{msgtype} has no field {target}")
    return plan


@functools.lru_cache(maxsize=64)
def _cached_plan(msgtype: str, name: str) -> tuple:
    return tuple(_plan(msgtype, name, msg_types.typestore()))


def field_of(data, msgtype: str, name: str):
    """One field (``header.frame_id`` for a nested one) of a serialized (CDR) ``msgtype`` message, decoded
    from its definition (the fields before it read in order, as the deserializer does), not the rest."""
    endian = ">" if data[1] == 0 else "<"
    pos, value = 0, None
    for step in _cached_plan(msgtype, name):
        if step[0] == "s":
            pos += -pos % 4
            size = struct.unpack_from(endian + "I", data, _CDR_HEADER_BYTES + pos)[0]
            at = _CDR_HEADER_BYTES + pos + 4
            value, pos = bytes(data[at:at + size - 1]).decode(), pos + 4 + size
        else:
            code, size = step
            pos += -pos % size
            value, pos = struct.unpack_from(endian + code, data, _CDR_HEADER_BYTES + pos)[0], pos + size
    return value


def sample_index_of(data) -> int:
    """``sample_index`` of a serialized SpindleSample."""
    return field_of(data, INDEXED_TYPE, "sample_index")


def layout_problem(path, topic: str, msgtype: str, msgdef: str) -> str | None:
    """Why a recorded ``topic`` cannot be read with this layout (a stamped planer_msgs type recorded in the v1
    layout, told by its embedded definition's first field), or None.  No definition: taken as current."""
    if msgtype not in STAMPED_TYPES or not msgdef:
        return None
    own = msgdef.split("\n=====", 1)[0]
    fields = [line.split("#", 1)[0].split() for line in own.splitlines()]
    fields = [f for f in fields if len(f) >= 2 and "=" not in f[1] and "=" not in f[0]]
    if fields and fields[0][:2] in (["std_msgs/Header", "header"], ["std_msgs/msg/Header", "header"]):
        return None
    return f"{path}: {topic} ({msgtype}) was recorded in the message layout {OLD_LAYOUT}; expected {LAYOUT}"


@dataclass
class IndexTrack:
    """Continuity of a ``sample_index`` stream: first, last, missing indices and how many gaps."""
    first: int | None = None
    last: int | None = None
    gaps: int = 0
    missing: int = 0
    out_of_order: int = 0

    def add(self, index: int) -> None:
        if self.last is None:
            self.first = self.last = index
        elif index > self.last:
            if index > self.last + 1:
                self.gaps += 1
                self.missing += index - self.last - 1
            self.last = index
        else:
            self.out_of_order += 1


@dataclass
class Summary:
    out_dir: str
    counts: dict = field(default_factory=dict)     # topic -> messages written
    index: IndexTrack = field(default_factory=IndexTrack)
    first_ns: int | None = None
    last_ns: int | None = None
    skipped: dict = field(default_factory=dict)    # topic -> why it was not recorded

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def duration_s(self) -> float:
        return 0.0 if self.first_ns is None else (self.last_ns - self.first_ns) * 1e-9

    def line(self, prog: str) -> str:
        """The one summary line: totals, per topic counts, sample_index continuity, skipped topics."""
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()))
        text = (f"{prog}: {self.out_dir}: {self.messages} messages on {len(self.counts)} topics "
                f"over {self.duration_s:.1f} s ({per_topic or 'none'})")
        if INDEXED_TOPIC in self.counts:
            i = self.index
            text += (f"; {INDEXED_TOPIC} sample_index {i.first}..{i.last}: {i.gaps} gaps, {i.missing} missing, "
                     f"{i.out_of_order} out of order")
        if self.skipped:
            text += "; not recorded: " + ", ".join(f"{t} ({why})" for t, why in sorted(self.skipped.items()))
        return text

    def as_dict(self) -> dict:
        i = self.index
        return {"out_dir": self.out_dir, "messages": self.messages, "duration_s": self.duration_s,
                "counts": dict(self.counts), "skipped": dict(self.skipped),
                "sample_index": {"first": i.first, "last": i.last, "gaps": i.gaps, "missing": i.missing,
                                 "out_of_order": i.out_of_order}}


class BagWriter:
    """A rosbag2 MCAP bag open for writing; topics may be added while recording."""

    def __init__(self, out_dir: str):
        path = Path(out_dir)
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()                   # rosbags creates the folder itself and refuses an existing one
        self._writer = Writer(path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {}
        self._indexed = None
        self.summary = Summary(str(out_dir))

    def has(self, topic: str) -> bool:
        return topic in self._connections

    def add_topic(self, topic: str, graph_type: str, offered: list[Qos], type_hash: str | None = None) -> None:
        """Register ``topic`` with its type's definition and the publishers' QoS.  ``type_hash`` (RIHS01,
        as the graph reports it) is used when given, else computed from the definition."""
        msgtype = msgtype_of(graph_type)
        store = msg_types.typestore()
        text, _ = msg_types.msgdef(msgtype)
        rihs01 = type_hash if type_hash and type_hash.startswith("RIHS01_") else store.hash_rihs01(msgtype)
        self._connections[topic] = self._writer.add_connection(topic, msgtype, msgdef=text, rihs01=rihs01,
                                                               offered_qos_profiles=list(offered))
        self.summary.counts[topic] = 0
        if topic == INDEXED_TOPIC and msgtype == INDEXED_TYPE:
            self._indexed = topic

    def write(self, topic: str, data, receive_time_ns: int) -> None:
        """Append one serialized message, stamped with its receive time (ns since the epoch)."""
        self._writer.write(self._connections[topic], receive_time_ns, data)
        s = self.summary
        s.counts[topic] += 1
        if topic == self._indexed:
            s.index.add(sample_index_of(data))
        if s.first_ns is None:
            s.first_ns = receive_time_ns
        s.last_ns = receive_time_ns if s.last_ns is None else max(s.last_ns, receive_time_ns)

    def close(self) -> Summary:
        """Finish the MCAP file (summary, indexes) and write ``metadata.yaml``."""
        self._writer.close()
        return self.summary
