"""The ComputeGrasp action's goals (``ros/goals.py``): feedback, cancel, concurrent goals, what a goal keeps,
the action server's end with the node.
"""

import math

import numpy as np
import trimesh
from action_msgs.msg import GoalStatus
from formclosure_interfaces.action import ComputeGrasp
from formclosure_interfaces.srv import PlanGrasp
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter

from formclosure_ros.ros.publishers import DIAGNOSTICS_QOS

from node_testing import (FORM_CLOSURE, LONG_PLAN, PAPER_FACES, PAPER_PARAMETERS, ROOT, TIMEOUT, mesh_msg,
                          positions)


def _feedback_topic(graph):
    """Every feedback message of the node's goals, read from the action's feedback topic with a deep
    queue (rclpy's ActionClient drops the feedback it takes after the goal's result, which a 10 ms plan
    delivers at once)."""
    messages = []
    graph.client_node.create_subscription(ComputeGrasp.Impl.FeedbackMessage,
                                          '/grasp_planner/compute_grasp/_action/feedback',
                                          lambda msg: messages.append(msg.feedback), DIAGNOSTICS_QOS)
    return messages


def test_a_goal_gets_feedback_each_iteration_and_the_result_of_the_service(planner_graph, paper_random_start):
    graph = planner_graph(overrides=PAPER_PARAMETERS)
    feedback = _feedback_topic(graph)
    handle = graph.send_goal(face_indices=PAPER_FACES, points=paper_random_start)
    assert handle.accepted
    status, result = graph.goal_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.status == FORM_CLOSURE, result.message
    assert graph.spin_until(lambda: len(feedback) == len(result.distance_history))
    # one message per iteration, carrying that iteration's figures and poses
    assert [f.iteration for f in feedback] == list(range(len(feedback)))
    np.testing.assert_allclose([f.distance_difference for f in feedback], result.distance_history)
    assert all(f.face_indices.tolist() == PAPER_FACES for f in feedback)
    assert all(f.fingertip_poses.header.frame_id == 'grasped_object' for f in feedback)
    assert feedback[-1].closure_status == 'form_closure'
    assert all(f.closure_status in ('outside', 'near_boundary', 'degenerate') for f in feedback[:-1])
    np.testing.assert_allclose(positions(feedback[-1].fingertip_poses), positions(result.fingertip_poses))
    assert all(math.isclose(f.po - f.pq, f.distance_difference, abs_tol=1e-9) for f in feedback)
    # the result is what the service answers to the same request
    answer = graph.plan(face_indices=PAPER_FACES, points=paper_random_start)
    assert answer.status == result.status and answer.iterations == result.iterations
    assert answer.epsilon == result.epsilon
    np.testing.assert_allclose(positions(answer.fingertip_poses), positions(result.fingertip_poses))


def test_best_epsilon_in_the_feedback_grows_with_the_grasps_found(planner_graph):
    graph = planner_graph()
    feedback = _feedback_topic(graph)
    handle = graph.send_goal(face_indices=PAPER_FACES, max_grasps=3)
    status, result = graph.goal_result(handle)
    assert status == GoalStatus.STATUS_SUCCEEDED and len(result.grasps) == 3
    graph.spin_until(lambda: False, timeout=0.3)
    best = [f.best_epsilon for f in feedback]
    assert best == sorted(best) and best[0] == 0.0  # nothing found before the first search ends
    epsilons = [g.epsilon for g in result.grasps]
    assert 0.0 < best[-1] <= max(epsilons) and any(math.isclose(best[-1], e) for e in epsilons)


def test_cancel_stops_a_long_goal_with_its_best_grasp(planner_graph, paper_random_start):
    graph = planner_graph(_threads(4), overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0)], subscribe=False)
    feedback = []
    handle = graph.send_goal(feedback=lambda msg: feedback.append(msg.feedback), points=paper_random_start,
                             **LONG_PLAN)
    assert handle.accepted
    assert graph.spin_until(lambda: len(feedback) >= 5, timeout=TIMEOUT)
    cancel = handle.cancel_goal_async()
    graph.executor.spin_until_future_complete(cancel, timeout_sec=TIMEOUT)
    assert cancel.done() and len(cancel.result().goals_canceling) == 1
    status, result = graph.goal_result(handle, timeout=5.0)  # within an iteration, not after 60 s
    assert status == GoalStatus.STATUS_CANCELED
    assert result.termination_reason == 'cancelled' and result.status == PlanGrasp.Response.NOT_FOUND
    assert len(result.fingertip_poses.poses) == 4 and len(result.contact_points) == 4  # the best so far
    assert 'cancelled' in result.message
    assert graph.node.plans_in_flight() == 0
    # the node serves the next goal and request
    status, result = graph.goal_result(graph.send_goal(face_indices=PAPER_FACES))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success
    assert graph.plan(face_indices=PAPER_FACES).success


def _threads(count):
    """An executor type with ``count`` threads (the node's main() sizes its own for its goals)."""
    return lambda context: MultiThreadedExecutor(num_threads=count, context=context)


def test_two_goals_at_once_when_the_parameter_allows(planner_graph, paper_random_start):
    overrides = [*PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0),
                 Parameter('max_concurrent_goals', value=2), Parameter('goal_queue_size', value=0)]
    graph = planner_graph(_threads(6), overrides=overrides, subscribe=False)
    first = graph.send_goal(points=paper_random_start, **LONG_PLAN)
    second = graph.send_goal(points=paper_random_start, **LONG_PLAN)
    assert first.accepted and second.accepted
    assert not graph.send_goal(face_indices=PAPER_FACES).accepted  # a third: rejected (no queue)
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 2, timeout=TIMEOUT)
    for handle in (first, second):
        graph.executor.spin_until_future_complete(handle.cancel_goal_async(), timeout_sec=TIMEOUT)
    assert [graph.goal_result(h, timeout=5.0)[0] for h in (first, second)] == [GoalStatus.STATUS_CANCELED] * 2


def _feedback_by_goal(graph):
    """Every feedback message of the node's goals, by goal id (bytes), in order of arrival."""
    messages = {}
    graph.client_node.create_subscription(
        ComputeGrasp.Impl.FeedbackMessage, '/grasp_planner/compute_grasp/_action/feedback',
        lambda msg: messages.setdefault(bytes(msg.goal_id.uuid), []).append(msg.feedback), DIAGNOSTICS_QOS)
    return messages


def test_goals_beyond_capacity_wait_in_order_and_feedback_gives_their_place(planner_graph):
    # the planning goal: an epsilon ascent on a torus, a few feedback messages a second for up to 60 s (a
    # search on the cube sends thousands, which would overwrite the reader's queue)
    graph = planner_graph(_threads(6), overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0), Parameter('goal_queue_size', value=3),
        Parameter('ascent_patience', value=100_000)], subscribe=False)
    feedback = _feedback_by_goal(graph)
    first = graph.send_goal(mesh_path=str(ROOT / 'test' / 'meshes' / 'torus_coacd.obj'))
    assert first.accepted and graph.spin_until(lambda: graph.node.plans_in_flight() == 1, timeout=TIMEOUT)
    queued = [graph.send_goal(face_indices=PAPER_FACES, max_grasps=k) for k in (1, 2, 3)]
    assert all(h.accepted for h in queued)
    assert not graph.send_goal(face_indices=PAPER_FACES).accepted  # 1 planning + 3 queued: full
    ids = [bytes(h.goal_id.uuid) for h in queued]

    def places():
        return [[f.queue_position for f in feedback.get(i, [])] for i in ids]
    assert graph.spin_until(lambda: places() == [[1], [2], [3]], timeout=TIMEOUT), places()
    assert graph.node.goals.queued() == 3 and graph.node.plans_in_flight() == 1  # queued goals do not plan

    # a cancel ends a queued goal at once; the goals behind it move up
    cancel = queued[1].cancel_goal_async()
    graph.executor.spin_until_future_complete(cancel, timeout_sec=TIMEOUT)
    status, result = graph.goal_result(queued[1], timeout=2.0)
    assert status == GoalStatus.STATUS_CANCELED and result.termination_reason == 'cancelled'
    assert 'nothing planned' in result.message and not result.fingertip_poses.poses
    assert graph.spin_until(lambda: places()[2] == [3, 2], timeout=TIMEOUT), places()
    assert places()[0] == [1]

    # the planning goal ends: the queued ones start in order and succeed, with iteration feedback
    graph.executor.spin_until_future_complete(first.cancel_goal_async(), timeout_sec=TIMEOUT)
    assert graph.goal_result(first, timeout=5.0)[0] == GoalStatus.STATUS_CANCELED
    results = [graph.goal_result(h) for h in (queued[0], queued[2])]
    assert [s for s, _ in results] == [GoalStatus.STATUS_SUCCEEDED] * 2
    assert [len(r.grasps) for _, r in results] == [1, 3]
    graph.spin_until(lambda: False, timeout=0.2)
    for i in (ids[0], ids[2]):
        positions_ = [f.queue_position for f in feedback[i]]
        waiting = [p for p in positions_ if p > 0]
        assert waiting == sorted(waiting, reverse=True) and positions_[len(waiting):] \
            and set(positions_[len(waiting):]) == {0}  # places first, then the plan's iterations
    assert len(graph.node.goals) == 0 and graph.node.goals.queued() == 0


def test_a_stopping_node_answers_its_queued_goals_at_once(planner_graph):
    overrides = [*PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0),
                 Parameter('ascent_patience', value=100_000)]
    graph = planner_graph(_threads(6), overrides=overrides, subscribe=False)
    first = graph.send_goal(mesh_path=str(ROOT / 'test' / 'meshes' / 'torus_coacd.obj'))
    queued = [graph.send_goal(face_indices=PAPER_FACES) for _ in range(2)]
    assert first.accepted and all(h.accepted for h in queued)
    assert graph.spin_until(lambda: graph.node.goals.queued() == 2, timeout=TIMEOUT)
    assert graph.node.cancel_plans() == 3  # what shutdown does
    results = [graph.goal_result(h, timeout=3.0) for h in (first, *queued)]
    assert all(status == GoalStatus.STATUS_ABORTED for status, _ in results)
    assert all(r.termination_reason == 'cancelled' for _, r in results)
    assert all('nothing planned' in r.message for _, r in results[1:])
    assert len(graph.node.goals) == 0 and graph.node.goals.queued() == 0


def test_destroying_the_node_takes_its_action_server_and_may_be_repeated(planner_graph):
    graph = planner_graph(subscribe=False)
    client = graph.action_client()
    assert client.server_is_ready()
    graph.node.destroy_node()
    graph.node.destroy_node()  # a second time: nothing left to destroy, no error
    graph.nodes.remove(graph.node)
    assert not graph.spin_until(client.server_is_ready, timeout=1.0)


# -- what a goal keeps -------------------------------------------------------------------------------------

def test_a_goal_keeps_no_inline_mesh_and_is_forgotten_after_goal_result_timeout(planner_graph, cube_path):
    """The action server keeps each goal's request until its result expires: the inline mesh is
    dropped once converted, and the goal itself after ``goal_result_timeout``."""
    graph = planner_graph(overrides=[Parameter('goal_result_timeout', value=1.0)])
    mesh = trimesh.load(cube_path, process=False, force='mesh').subdivide()
    goal = graph.send_goal(face_indices=PAPER_FACES, mesh=mesh_msg(mesh.vertices, mesh.faces))
    assert goal.accepted
    status, result = graph.goal_result(goal)
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success, result.message
    kept = graph.node._action._goal_handles  # rclpy's own table of the goals it keeps
    request = kept[bytes(goal.goal_id.uuid)].request
    assert len(request.mesh.vertices) == 0 and len(request.mesh.triangles) == 0
    assert graph.spin_until(lambda: not kept, timeout=5.0), 'the goal outlived goal_result_timeout'
    late = goal.get_result_async()
    graph.executor.spin_until_future_complete(late, timeout_sec=5.0)
    assert late.done() and late.result().status == GoalStatus.STATUS_UNKNOWN
