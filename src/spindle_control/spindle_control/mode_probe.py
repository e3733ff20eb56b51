"""Asks every publisher of the sample topic for its ``mode`` parameter, for ``plant_clock.PlantClock``.

The ROS half of watchdog_clock 'plant': ``poll`` (from a timer, and at the first sample) looks the topic's
publishers up, tells the clock who is there, and asks each one not answered yet through its
``get_parameters`` service, once it is ready.  An answer without a string ``mode`` is reported as '' (the
clock takes it for real time).  A GetParameters client is kept per publisher and dropped when it leaves.
"""
import time

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters

from planer_tools.graph import fully_qualified

from .plant_clock import PlantClock

__all__ = ["ModeProbe"]


class ModeProbe:
    """The mode questions of one node for one ``PlantClock``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the clients.
    topic : str
        The topic whose publishers are asked (the samples).
    clock : PlantClock
        Told about the publishers and their answers.
    """

    def __init__(self, node, topic: str, clock: PlantClock):
        self._node, self._topic, self._clock = node, topic, clock
        self._clients, self._asked = {}, set()

    def poll(self) -> None:
        """Look the publishers up; ask the new ones for their mode (nothing after ``destroy``)."""
        if self._clients is None:
            return
        node, clock = self._node, self._clock
        pubs = {(i.node_namespace, i.node_name) for i in node.get_publishers_info_by_topic(self._topic)}
        for key in clock.publishers(pubs, time.monotonic()):
            if key in self._clients:
                node.destroy_client(self._clients.pop(key))
            self._asked.discard(key)
        for key in clock.unanswered():
            client = self._clients.get(key)
            if client is None:
                client = self._clients[key] = node.create_client(GetParameters,
                                                                 f"{fully_qualified(*key)}/get_parameters")
            if key not in self._asked and client.service_is_ready():
                self._asked.add(key)
                future = client.call_async(GetParameters.Request(names=["mode"]))
                future.add_done_callback(lambda f, key=key: self._answered(key, f))

    def _answered(self, key, future) -> None:
        if self._clients is None or future.cancelled() or future.exception() is not None:
            return
        values = future.result().values
        mode = values[0].string_value if values and values[0].type == ParameterType.PARAMETER_STRING else ""
        self._clock.answered(key, mode, time.monotonic())

    def destroy(self) -> None:
        """Drop every client (the node's configuration is released); later answers are ignored."""
        for client in (self._clients or {}).values():
            self._node.destroy_client(client)
        self._clients, self._asked = None, set()
