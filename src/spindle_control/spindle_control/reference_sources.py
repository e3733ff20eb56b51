"""Whose run-out references the controller takes (the node's ``reference_publishers``), without ROS.

A reference must name its publisher; the name (fully qualified, or the node name alone) must be one of
the allowed ones, and it must be on the graph as a publisher of the reference topic.  Discovery may lag
the latched message, so a name not on the graph yet is waited for ``GRAPH_WAIT_S`` before the reference
is refused.  Refusals are counted per claimed publisher (``refused``, reported in the node's status).
"""
from __future__ import annotations

__all__ = ["ReferenceSources", "GRAPH_WAIT_S", "WAIT"]

GRAPH_WAIT_S = 1.0    # a reference whose publisher is not on the graph yet waits this long
WAIT = ""             # ``problem``'s answer for "not on the graph yet: look again"


class ReferenceSources:
    """The allowed publishers and the refusals so far.

    Parameters
    ----------
    allowed : sequence of str
        Node names or fully qualified names.
    topic : str
        The reference topic (named in the refusal of a publisher not on it).
    """

    def __init__(self, allowed, topic: str):
        self.allowed, self.topic = tuple(allowed), topic
        self.refused = {}      # claimed publisher -> references refused

    def problem(self, publisher: str, on_graph, waited_s: float) -> str | None:
        """Why a reference from ``publisher`` is not taken.

        Parameters
        ----------
        publisher : str
            The name the reference gives ('' : none).
        on_graph : collection of str
            Fully qualified names publishing on the reference topic now.
        waited_s : float
            How long this reference has waited for its publisher to appear [s].

        Returns
        -------
        str or None
            None: taken; ``WAIT``: not on the graph yet, look again; otherwise the reason.
        """
        if not publisher:
            return "names no publisher"
        short = publisher.rsplit("/", 1)[-1]
        if publisher not in self.allowed and short not in self.allowed:
            return f"from {publisher}, not an allowed publisher ({', '.join(self.allowed)})"
        if publisher not in on_graph:
            if waited_s < GRAPH_WAIT_S:
                return WAIT
            return f"from {publisher}, which does not publish on {self.topic} (name not on the graph)"
        return None

    def count_refusal(self, publisher: str) -> int:
        """One more reference refused from ``publisher`` ('' : '<unnamed>'); returns the count so far."""
        name = publisher or "<unnamed>"
        self.refused[name] = self.refused.get(name, 0) + 1
        return self.refused[name]
