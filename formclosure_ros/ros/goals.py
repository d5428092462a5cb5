"""The action's goals: accepted up to a capacity, registered so that a cancel finds them, finished in the
state their outcome says (succeeded, canceled or aborted)."""

from __future__ import annotations

import time
from typing import Callable

import rclpy
from formclosure_interfaces.action import ComputeGrasp
from rclpy.action import CancelResponse, GoalResponse

from formclosure_ros.ros.convert import Answer
from formclosure_ros.ros.plans import Plan, PlanRegister

#: Seconds an accepted goal holds its slot until it starts (a goal whose acceptance could not be sent
#: never starts: its slot is free again after this).
ACCEPT_WINDOW = 2.0
#: Seconds a goal whose cancel was accepted waits for rclpy to mark it canceling, so that it ends
#: CANCELED even when its plan ended at once.
CANCEL_STATE_WAIT = 0.2

#: ``serve(request, plan, feedback, goal_handle)``: the node's answer to one request.
Serve = Callable[..., Answer]


class Goals:
    """The callbacks of the ``~/compute_grasp`` action server, and the goals accepted and unfinished.

    Parameters
    ----------
    capacity
        Goals at most accepted and unfinished at once (more are rejected; the client may send them
        again).
    plans
        The node's register: its lock guards the goals too, and a node that is stopping accepts none.
    serve
        Plans one goal's request (with its feedback) and returns the answer.
    logger, context
        The node's logger and rclpy context.
    """

    def __init__(self, capacity: int, plans: PlanRegister, serve: Serve, logger, context) -> None:
        self.capacity = capacity
        self._plans = plans
        self._serve = serve
        self._logger = logger
        self._context = context
        self._goals: dict[bytes, Plan] = {}  # accepted goals, until their result is set
        self._accepting: list[float] = []  # goals accepted, not yet handed over (monotonic times)

    def __len__(self) -> int:
        """Goals accepted whose result is not set yet."""
        with self._plans.lock:
            return len(self._goals)

    def plans(self) -> list[Plan]:
        """The goals' plans (a node that stops cancels them with the others)."""
        with self._plans.lock:
            return list(self._goals.values())

    def on_goal(self, goal_request) -> GoalResponse:
        """Accept a goal while fewer than ``capacity`` are accepted and unfinished; reject it otherwise."""
        with self._plans.lock:
            now = time.monotonic()
            self._accepting = [t for t in self._accepting if now - t < ACCEPT_WINDOW]
            busy = len(self._goals) + len(self._accepting)
            if self._plans.stopping or busy >= self.capacity:
                self._logger.info(f'compute_grasp: goal rejected, {busy} of max_concurrent_goals = '
                                  f'{self.capacity} running')
                return GoalResponse.REJECT
            self._accepting.append(now)
        return GoalResponse.ACCEPT

    def on_accepted(self, goal_handle) -> None:
        """Register an accepted goal (so that a cancel finds it), then start it."""
        with self._plans.lock:
            if self._accepting:
                self._accepting.pop(0)
            self._goals[bytes(goal_handle.goal_id.uuid)] = Plan(watched=False)
        goal_handle.execute()

    def on_cancel(self, goal_handle) -> CancelResponse:
        """Accept every cancel request: the goal's search stops within an iteration."""
        with self._plans.lock:
            plan = self._goals.get(bytes(goal_handle.goal_id.uuid))
        if plan is not None:
            plan.cancel_requested = True
            plan.cancel.set()
        return CancelResponse.ACCEPT

    def execute(self, goal_handle) -> ComputeGrasp.Result:
        """Plan a goal with feedback; succeeded (form closure), canceled (on request) or aborted."""
        key = bytes(goal_handle.goal_id.uuid)
        with self._plans.lock:
            plan = self._goals.setdefault(key, Plan(watched=False))
            if self._plans.stopping:
                plan.cancel.set()
        try:
            answer = self._serve(goal_handle.request, plan, feedback=goal_handle.publish_feedback,
                                 goal_handle=goal_handle)
            if plan.cancel_requested:  # rclpy marks the goal canceling just after our callback
                end = time.monotonic() + CANCEL_STATE_WAIT
                while not goal_handle.is_cancel_requested and time.monotonic() < end:
                    time.sleep(0.005)
            return self._finish(goal_handle, answer)
        finally:
            with self._plans.lock:
                self._goals.pop(key, None)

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
