"""planer-bridge's core: which graph topics are channels, and which channels someone watches.

No ROS and no server here: the shell (``bridge_cli``) feeds in the graph's topic list and the clients'
(un)subscriptions, and acts on the answers (advertise, close, subscribe, unsubscribe on ROS).
"""
import re
from dataclasses import dataclass

MESSAGE_ENCODING = "cdr"          # payloads pass through as the DDS serialised them
DEFAULT_HOST = "127.0.0.1"        # loopback: the machine's topics are not for the whole network
DEFAULT_PORT = 8765               # Foxglove's default WebSocket port
GRAPH_POLL_S = 1.0

_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_TOPIC = re.compile(rf"^/{_TOKEN}(/{_TOKEN})*$")


def topic_name_problem(name: str) -> str | None:
    """Why ``name`` is not an absolute ROS topic name (``/spindle/sample``), or None."""
    if _TOPIC.match(name):
        return None
    return f"topic {name!r}: expected an absolute ROS topic name such as /spindle/sample"


@dataclass(frozen=True)
class GraphChange:
    add: tuple[tuple[str, str], ...]   # (topic, type) to advertise
    remove: tuple[str, ...]            # topics whose channel to close


def graph_change(advertised: dict, graph, wanted: frozenset | None = None) -> GraphChange:
    """What to advertise and close so the channels follow ``graph``.

    ``advertised``: topic -> type of the open channels; ``graph``: (topic, [types]) as
    ``get_topic_names_and_types`` lists them; ``wanted``: only these topics (None: all). A topic with
    more than one type is left out (no single schema fits it); a changed type is closed and re-advertised.
    """
    live = {topic: types[0] for topic, types in graph
            if len(types) == 1 and (wanted is None or topic in wanted)}
    remove = tuple(sorted(t for t, ty in advertised.items() if live.get(t) != ty))
    add = tuple(sorted((t, ty) for t, ty in live.items() if advertised.get(t) != ty))
    return GraphChange(add, remove)


class Watchers:
    """The clients subscribed to each channel: a channel's ROS subscription lives while it has one."""

    def __init__(self):
        self._clients = {}   # channel id -> set of client ids

    def subscribe(self, channel_id: int, client_id: int) -> bool:
        """Count a client in; True when it is the channel's first (time to subscribe on ROS)."""
        clients = self._clients.setdefault(channel_id, set())
        first = not clients
        clients.add(client_id)
        return first

    def unsubscribe(self, channel_id: int, client_id: int) -> bool:
        """Count a client out; True when it was the channel's last (time to unsubscribe on ROS)."""
        clients = self._clients.get(channel_id)
        if not clients or client_id not in clients:
            return False
        clients.discard(client_id)
        if clients:
            return False
        del self._clients[channel_id]
        return True

    def forget(self, channel_id: int) -> None:
        """The channel is closed: nobody watches it any more."""
        self._clients.pop(channel_id, None)

    def watched(self, channel_id: int) -> bool:
        return bool(self._clients.get(channel_id))
