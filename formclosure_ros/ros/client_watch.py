"""The client watch: a ``~/plan_grasp`` request stops once every client that could have sent it has gone."""

from __future__ import annotations

from rclpy.node import Node

from formclosure_ros.ros.plans import PlanRegister

#: Seconds between two looks at the service's clients.
CLIENT_WATCH_PERIOD = 0.25


def request_topic(service_name: str) -> str:
    """The DDS topic a client writes its requests of ``service_name`` on: each client is one writer of it.

    This is the rmw's name mangling (``rq`` + service name + ``Request``), the same in Fast DDS and
    Cyclone DDS; the graph API gives writers of a topic, not clients of a service.
    """
    return f'rq{service_name}Request'


class ClientWatch:
    """Cancel each watched plan none of whose possible senders is still a client.

    A service callback is not told which client sent its request, but the sender was among the clients
    present when the request was taken; once all of those are gone, nobody can receive the answer. With
    other clients that stay, a plan whose own client left runs to its end.

    Parameters
    ----------
    node
        The node whose graph is read.
    service_name
        The fully qualified name of the watched service.
    plans
        The register of the plans in flight.
    """

    def __init__(self, node: Node, service_name: str, plans: PlanRegister) -> None:
        self._node = node
        self._topic = request_topic(service_name)
        self._plans = plans

    def clients(self) -> frozenset[bytes]:
        """The endpoint ids of the service's clients now (empty if the graph does not say)."""
        try:
            writers = self._node.get_publishers_info_by_topic(self._topic, no_mangle=True)
        except Exception:  # noqa: BLE001 - no graph information: nothing is watched, nothing stopped
            return frozenset()
        return frozenset(bytes(w.endpoint_gid) for w in writers)

    def check(self) -> None:
        """One look (the node's timer calls it every :data:`CLIENT_WATCH_PERIOD` seconds)."""
        watched = self._plans.watched()
        if not watched:
            return
        present = self.clients()
        for plan in watched:
            if not plan.settled:
                # The graph may learn of a new client after its first request: the clients of the first
                # check count as possible senders too.  Still none: no information, never stopped.
                plan.clients |= present
                plan.settled = True
            elif not plan.clients & present:
                plan.orphaned = True
                plan.cancel.set()
