"""The action's goals: up to a capacity planned at once, more waiting in a bounded queue (their feedback
says their place), registered so that a cancel finds them, finished in the state their outcome says
(succeeded, canceled or aborted)."""

from __future__ import annotations

import collections
import time
from typing import Callable

import rclpy
from formclosure_interfaces.action import ComputeGrasp
from rclpy.action import CancelResponse, GoalResponse

from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import PlanResult
from formclosure_ros.ros.convert import Answer
from formclosure_ros.ros.plans import Plan, PlanRegister

#: Seconds an accepted goal holds its slot until it starts (a goal whose acceptance could not be sent
#: never starts: its slot is free again after this).
ACCEPT_WINDOW = 2.0
#: Seconds at most a goal whose cancel was accepted waits for rclpy to mark it canceling (rclpy does so
#: right after the cancel callback), so that it ends CANCELED even when its plan ended at once.
CANCEL_STATE_WAIT = 2.0

#: ``serve(request, plan, feedback, goal_handle)``: the node's answer to one request.
Serve = Callable[..., Answer]
#: ``unplanned(result)``: the node's answer of a result it did not plan (nothing is published).
Unplanned = Callable[[PlanResult], Answer]

#: The message of a goal cancelled (by its client, a deactivate or shutdown) before its plan started.
CANCELLED_BEFORE_START = 'cancelled before its plan started (in the goal queue): nothing planned'


class Goals:
    """The callbacks of the ``~/compute_grasp`` action server, and the goals accepted and unfinished.

    Parameters
    ----------
    capacity
        Goals planned at once (``max_concurrent_goals``).
    queue_size
        Goals accepted beyond those, waiting in order of acceptance (``goal_queue_size``); more are
        rejected (the client may send them again).
    plans
        The node's register: its lock guards the goals too, and a node that is stopping accepts none.
    serve
        Plans one goal's request (with its feedback) and returns the answer.
    unplanned
        The answer of a goal cancelled before its plan started.
    logger, context
        The node's logger and rclpy context.
    """

    def __init__(self, capacity: int, queue_size: int, plans: PlanRegister, serve: Serve,
                 unplanned: Unplanned, logger, context) -> None:
        self.capacity = capacity
        self.queue_size = queue_size
        self._plans = plans
        self._serve = serve
        self._unplanned = unplanned
        self._logger = logger
        self._context = context
        self._goals: dict[bytes, Plan] = {}  # accepted goals, until their result is set
        self._accepting: list[float] = []  # goals accepted, not yet handed over (monotonic times)
        self._queue: collections.deque = collections.deque()  # goal handles waiting, first to start first
        self._running = 0  # goals handed to the executor (planning, or answering a cancel in the queue)
        self._told: dict[bytes, int] = {}  # the place each queued goal was last told
        self._cancelled_early: set[bytes] = set()  # cancelled between acceptance and on_accepted

    def __len__(self) -> int:
        """Goals accepted whose result is not set yet (queued ones too)."""
        with self._plans.lock:
            return len(self._goals)

    def queued(self) -> int:
        """Goals waiting in the queue."""
        with self._plans.lock:
            return len(self._queue)

    def plans(self) -> list[Plan]:
        """The goals' plans (a node that stops cancels them with the others)."""
        with self._plans.lock:
            return list(self._goals.values())

    def on_goal(self, goal_request) -> GoalResponse:
        """Accept a goal while fewer than ``capacity + queue_size`` are accepted and unfinished."""
        with self._plans.lock:
            now = time.monotonic()
            self._accepting = [t for t in self._accepting if now - t < ACCEPT_WINDOW]
            busy = len(self._goals) + len(self._accepting)
            if self._plans.stopping or busy >= self.capacity + self.queue_size:
                self._logger.info(f'compute_grasp: goal rejected, {busy - len(self._queue)} planning and '
                                  f'{len(self._queue)} queued (max_concurrent_goals = {self.capacity}, '
                                  f'goal_queue_size = {self.queue_size})')
                return GoalResponse.REJECT
            self._accepting.append(now)
        return GoalResponse.ACCEPT

    def on_accepted(self, goal_handle) -> None:
        """Register an accepted goal (so that a cancel finds it), then start it or queue it."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._plans.lock:
            if self._accepting:
                self._accepting.pop(0)
            plan = self._goals.setdefault(key, Plan(watched=False))
            if key in self._cancelled_early or goal_handle.is_cancel_requested:
                self._cancelled_early.discard(key)
                plan.cancel_requested = True
                plan.cancel.set()
            start = self._running < self.capacity or self._plans.stopping or plan.cancel.is_set()
            if start:
                self._running += 1
            else:
                self._queue.append(goal_handle)
        if start:
            self._start(goal_handle)
        else:
            self._tell_places()

    def on_cancel(self, goal_handle) -> CancelResponse:
        """Accept every cancel request: a planning goal stops within an iteration, a queued one at once."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._plans.lock:
            plan = self._goals.get(key)
            if plan is not None:
                plan.cancel_requested = True
                plan.cancel.set()
            elif goal_handle.is_active:  # accepted, not registered yet: on_accepted sees it
                self._cancelled_early.add(key)
            queued = goal_handle in self._queue
            if queued:
                self._queue.remove(goal_handle)
                self._running += 1
        if queued:
            self._start(goal_handle)  # answers at once (CANCELED), see execute()
            self._tell_places()
        return CancelResponse.ACCEPT

    def release_queued(self) -> None:
        """Hand every queued goal to the executor (their plans cancelled first: each answers at once)."""
        with self._plans.lock:
            released = list(self._queue)
            self._queue.clear()
            self._running += len(released)
        for goal_handle in released:
            self._start(goal_handle)

    def execute(self, goal_handle) -> ComputeGrasp.Result:
        """Plan a goal with feedback; succeeded (form closure), canceled (on request) or aborted."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._plans.lock:
            plan = self._goals.setdefault(key, Plan(watched=False))
            if self._plans.stopping:
                plan.cancel.set()
        try:
            if plan.cancel.is_set():  # cancelled in the queue, or before its task ran
                answer = self._unplanned(PlanResult(PlanStatus.NOT_FOUND, CANCELLED_BEFORE_START,
                                                    Termination.CANCELLED))
            else:
                answer = self._serve(goal_handle.request, plan, feedback=goal_handle.publish_feedback,
                                     goal_handle=goal_handle)
            if plan.cancel_requested:  # rclpy marks the goal canceling just after our callback
                end = time.monotonic() + CANCEL_STATE_WAIT
                while not goal_handle.is_cancel_requested and time.monotonic() < end:
                    time.sleep(0.005)
            return self._finish(goal_handle, answer)
        finally:
            self._done(key)

    def _start(self, goal_handle) -> None:
        """Hand a goal (counted in ``_running``) to the executor; never raises.

        rclpy's ``execute()`` checks whether a cancel was asked, then marks the goal executing: a cancel
        taken in between makes the second step fail, and the goal is handed over again (as a canceling
        goal: it is scheduled only).  A goal that cannot be handed over (the node is going) is let go.
        """
        for _ in range(2):
            try:
                goal_handle.execute()
                return
            except Exception:  # RCLError: the cancel came in between; or the action server is gone
                continue
        self._done(bytes(goal_handle.goal_id.uuid))

    def _done(self, key: bytes) -> None:
        """A goal handed over has ended: its slot goes to the first goal queued."""
        with self._plans.lock:
            self._goals.pop(key, None)
            self._running -= 1
            following = self._queue.popleft() if self._queue and self._running < self.capacity else None
            if following is not None:
                self._running += 1
        if following is not None:
            self._start(following)
            self._tell_places()

    def _tell_places(self) -> None:
        """Feedback to each queued goal whose place is new: its place in the queue (1 = the next)."""
        with self._plans.lock:
            places = {bytes(h.goal_id.uuid): (place, h) for place, h in enumerate(self._queue, start=1)}
            news = [(place, h) for key, (place, h) in places.items() if self._told.get(key) != place]
            self._told = {key: place for key, (place, _) in places.items()}
        for place, goal_handle in news:
            try:
                goal_handle.publish_feedback(ComputeGrasp.Feedback(queue_position=place))
            except Exception as exc:  # the goal or the node is being destroyed: it hears at its end
                if not self._plans.stopping and rclpy.ok(context=self._context):
                    self._logger.warning(f'compute_grasp: the place of a queued goal was not sent: {exc}')

    def _finish(self, goal_handle, answer: Answer) -> ComputeGrasp.Result:
        result = answer.fill(ComputeGrasp.Result())
        try:
            if goal_handle.is_cancel_requested:
                goal_handle.canceled()
            elif answer.result.success:
                goal_handle.succeed()
            else:
                goal_handle.abort()
        except Exception:  # the node is being destroyed or the context shut down: the goal is abandoned
            if not self._plans.stopping and rclpy.ok(context=self._context):
                raise
        return result
