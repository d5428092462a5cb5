"""The plans being served: each one's cancel flag, in one register that shutdown and the client watch stop."""

from __future__ import annotations

import threading
from contextlib import contextmanager
from typing import Iterable, Iterator


class Plan:
    """One request being served: its cancel flag and the clients that could have sent it.

    Parameters
    ----------
    clients
        Endpoint ids of the ``~/plan_grasp`` clients present when the request was taken.
    watched
        Whether the client watch may stop it (False for a goal, whose client cancels it itself, and for
        ``~/list_faces``).
    """

    __slots__ = ('cancel', 'clients', 'orphaned', 'settled', 'watched', 'cancel_requested')

    def __init__(self, clients: frozenset[bytes] = frozenset(), watched: bool = True) -> None:
        self.cancel = threading.Event()
        self.clients = clients
        self.watched = watched
        self.orphaned = False  # stopped by the client watch: every possible sender has gone
        self.settled = False  # the clients of the watch's first check were added
        self.cancel_requested = False  # a goal's client asked to cancel it


class PlanRegister:
    """The plans in flight, and whether the node is stopping (then a new plan is cancelled at once).

    ``lock`` is re-entrant: the signal handler takes it on the main thread, and the goals keep their own
    plans under it so that :meth:`stop` sees them together.
    """

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self.stopping = False
        self._plans: set[Plan] = set()

    @contextmanager
    def serving(self, plan: Plan) -> Iterator[Plan]:
        """Register ``plan`` while the block runs (cancelled at once when the node is stopping)."""
        with self.lock:
            self._plans.add(plan)
            if self.stopping:
                plan.cancel.set()
        try:
            yield plan
        finally:
            with self.lock:
                self._plans.discard(plan)

    def __len__(self) -> int:
        with self.lock:
            return len(self._plans)

    def watched(self) -> list[Plan]:
        """The plans the client watch looks after now: watched, not cancelled, with senders to check."""
        with self.lock:
            return [p for p in self._plans if p.watched and not p.cancel.is_set()
                    and (p.clients or not p.settled)]

    def stop(self, others: Iterable[Plan] = ()) -> int:
        """Mark the node stopping and cancel every plan, and ``others``; returns how many there were."""
        with self.lock:
            self.stopping = True
            return self.cancel(others)

    def cancel(self, others: Iterable[Plan] = ()) -> int:
        """Cancel every plan, and ``others`` (each answers with what it has); returns how many there were."""
        with self.lock:
            plans = self._plans | set(others)
            for plan in plans:
                plan.cancel.set()
            return len(plans)
