"""The budget of one request: its deadline and a cancel flag, which every loop of the solver checks.

A plan stops at its deadline (``max_planning_time`` after the request began) or as soon as its cancel
flag is set (by the node on shutdown, or by a client), within one iteration: the search, the restarts,
the face sets of automatic faces, the sampling and the refinement all ask :meth:`Budget.expired`.
"""

from __future__ import annotations

import threading
import time

from formclosure_ros.common.outcomes import Termination


class Budget:
    """A deadline (a ``time.perf_counter()`` value) and a cancel flag (a :class:`threading.Event`).

    Parameters
    ----------
    seconds
        Time from now (or from ``start``) to the deadline.
    cancel
        The flag whose setting stops the plan; a new one when omitted.
    start
        ``time.perf_counter()`` value the seconds count from (default: now).
    """

    def __init__(self, seconds: float, cancel: threading.Event | None = None, start: float | None = None):
        self.start = time.perf_counter() if start is None else start
        self.deadline = self.start + seconds
        self.cancel = cancel if cancel is not None else threading.Event()

    @classmethod
    def of(cls, budget: "Budget | None", seconds: float) -> "Budget":
        """``budget`` itself, or (for None) a new budget of ``seconds`` from now."""
        if budget is None:
            return cls(seconds)
        if not isinstance(budget, Budget):
            raise TypeError(f"budget must be a Budget or None, got {type(budget).__name__}")
        return budget

    def expired(self) -> bool:
        """The deadline has passed or the plan was cancelled."""
        return self.cancel.is_set() or time.perf_counter() >= self.deadline

    def why(self) -> Termination:
        """The termination of a plan stopped by this budget."""
        return Termination.CANCELLED if self.cancel.is_set() else Termination.TIME_LIMIT

    def share(self, fraction: float) -> "Budget":
        """A budget with the same flag that ends after ``fraction`` of the time left."""
        now = time.perf_counter()
        return Budget(fraction * max(self.deadline - now, 0.0), self.cancel, start=now)
