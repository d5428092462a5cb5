"""The managed node (``managed`` true): every lifecycle transition through the standard ``lifecycle_msgs``
services, what each state serves, and the plain node, which has none of them."""

import time

import pytest
from action_msgs.msg import GoalStatus
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter

from node_testing import FORM_CLOSURE, LONG_PLAN, PAPER_FACES, PAPER_PARAMETERS, TIMEOUT

UNAVAILABLE = PlanGrasp.Response.UNAVAILABLE
MANAGED = Parameter('managed', value=True)


def _state(graph) -> str:
    return graph.call(GetState, 'get_state', GetState.Request()).current_state.label


def _change(graph, transition_id) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition_id))
    return graph.call(ChangeState, 'change_state', request, timeout=30.0).success


def _unavailable(graph, state):
    """Every request kind is answered, none planned, and the message says why."""
    answer = graph.plan(face_indices=PAPER_FACES)
    assert answer.status == UNAVAILABLE and not answer.success, answer.message
    assert answer.termination_reason == 'inactive' and f'is {state}' in answer.message
    assert 'activate' in answer.message and not answer.fingertip_poses.poses
    faces = graph.list_faces()
    assert not faces.success and f'is {state}' in faces.message and not len(faces.indices)
    status, result = graph.goal_result(graph.send_goal(face_indices=PAPER_FACES))
    assert status == GoalStatus.STATUS_ABORTED and result.status == UNAVAILABLE
    assert f'is {state}' in result.message


def _threads(context):
    return MultiThreadedExecutor(num_threads=6, context=context)


def test_every_transition_and_what_each_state_serves(planner_graph, tmp_path):
    graph = planner_graph(overrides=[MANAGED, *PAPER_PARAMETERS,
                                     Parameter('grasp_database', value=str(tmp_path))])
    node = graph.node
    services = {s.srv_name.rsplit('/', 1)[-1] for s in node.services}
    assert services >= {'change_state', 'get_state', 'get_available_states', 'get_available_transitions',
                        'get_transition_graph'}
    assert _state(graph) == 'unconfigured'
    assert node.meshes.loads == 0 and node.objects.current_database is None  # nothing read before configure
    transitions = graph.call(GetAvailableTransitions, 'get_available_transitions',
                             GetAvailableTransitions.Request()).available_transitions
    assert {t.transition.label for t in transitions} == {'configure', 'shutdown'}
    _unavailable(graph, 'unconfigured')
    assert not graph.markers and not graph.poses  # an unavailable answer publishes nothing

    assert _change(graph, Transition.TRANSITION_CONFIGURE) and _state(graph) == 'inactive'
    assert node.meshes.loads == 1 and len(node.meshes) == 1  # configure loaded the mesh
    assert node.objects.current_database.path == str(tmp_path)
    _unavailable(graph, 'inactive')

    assert _change(graph, Transition.TRANSITION_ACTIVATE) and _state(graph) == 'active'
    answer = graph.plan(face_indices=PAPER_FACES)
    assert answer.status == FORM_CLOSURE and node.meshes.loads == 1  # served from the mesh configure loaded
    assert graph.list_faces().success
    status, result = graph.goal_result(graph.send_goal(face_indices=PAPER_FACES))
    assert status == GoalStatus.STATUS_SUCCEEDED and result.success

    assert _change(graph, Transition.TRANSITION_DEACTIVATE) and _state(graph) == 'inactive'
    _unavailable(graph, 'inactive')
    assert _change(graph, Transition.TRANSITION_ACTIVATE) and graph.plan(face_indices=PAPER_FACES).success
    assert _change(graph, Transition.TRANSITION_DEACTIVATE)
    assert _change(graph, Transition.TRANSITION_CLEANUP) and _state(graph) == 'unconfigured'
    assert len(node.meshes) == 0 and node.meshes.bytes == 0 and node.objects.current_database is None
    _unavailable(graph, 'unconfigured')

    # configured again from the start: it serves as before
    assert _change(graph, Transition.TRANSITION_CONFIGURE) and _change(graph, Transition.TRANSITION_ACTIVATE)
    assert graph.plan(face_indices=PAPER_FACES).success and node.meshes.loads == 2
    assert _change(graph, Transition.TRANSITION_ACTIVE_SHUTDOWN) and _state(graph) == 'finalized'
    assert node.finalized and len(node.meshes) == 0
    answer = graph.plan(face_indices=PAPER_FACES)  # answered until the process ends, nothing planned
    assert answer.status == UNAVAILABLE and 'is finalized' in answer.message
    assert not graph.send_goal(face_indices=PAPER_FACES).accepted  # a node that stops takes no goal


def test_deactivate_stops_the_plans_in_flight_and_they_answer(planner_graph, paper_random_start):
    graph = planner_graph(_threads, overrides=[MANAGED, *PAPER_PARAMETERS,
                                               Parameter('max_planning_time', value=60.0)], subscribe=False)
    node = graph.node
    assert _change(graph, Transition.TRANSITION_CONFIGURE) and _change(graph, Transition.TRANSITION_ACTIVATE)
    long_plan = graph.plan_async(points=paper_random_start, **LONG_PLAN)
    goal = graph.send_goal(points=paper_random_start, **LONG_PLAN)
    assert goal.accepted
    assert graph.spin_until(lambda: node.plans_in_flight() == 2 and node.goals_in_flight() == 1,
                            timeout=TIMEOUT)
    graph.spin_until(lambda: False, timeout=0.3)  # some iterations: a best grasp so far
    started = time.monotonic()
    assert _change(graph, Transition.TRANSITION_DEACTIVATE) and _state(graph) == 'inactive'
    graph.executor.spin_until_future_complete(long_plan, timeout_sec=TIMEOUT)
    assert long_plan.done() and time.monotonic() - started < 2.0  # within an iteration, not after 60 s
    answer = long_plan.result()
    assert answer.termination_reason == 'cancelled' and len(answer.contact_points) == 4  # the best so far
    status, result = graph.goal_result(goal, timeout=2.0)
    assert status == GoalStatus.STATUS_ABORTED and result.termination_reason == 'cancelled'
    assert node.plans_in_flight() == 0 and node.goals_in_flight() == 0


@pytest.mark.parametrize('transition, before', [
    (Transition.TRANSITION_UNCONFIGURED_SHUTDOWN, ()),
    (Transition.TRANSITION_INACTIVE_SHUTDOWN, (Transition.TRANSITION_CONFIGURE,)),
])
def test_shutdown_from_each_state_finalizes(planner_graph, transition, before):
    graph = planner_graph(overrides=[MANAGED], subscribe=False)
    for step in before:
        assert _change(graph, step)
    assert _change(graph, transition) and _state(graph) == 'finalized' and graph.node.finalized


def test_a_mesh_that_cannot_be_loaded_fails_configure_and_stays_unconfigured(planner_graph, tmp_path):
    missing = tmp_path / 'missing.stl'
    graph = planner_graph(overrides=[MANAGED, Parameter('mesh_path', value=str(missing))], subscribe=False)
    assert not _change(graph, Transition.TRANSITION_CONFIGURE)
    assert _state(graph) == 'unconfigured'
    # fixed at runtime (an unconfigured node takes parameters), configure succeeds
    assert graph.set_parameter('mesh_path', 'package://formclosure_ros/meshes/example1_cube.obj').successful
    assert _change(graph, Transition.TRANSITION_CONFIGURE) and _state(graph) == 'inactive'


def test_managed_is_read_only_and_the_plain_node_has_no_lifecycle_services(planner_graph):
    graph = planner_graph(subscribe=False)
    assert not graph.set_parameter('managed', True).successful
    # the node's own services (the graph may still hold an earlier test's node of the same name)
    services = {s.srv_name.rsplit('/', 1)[-1] for s in graph.node.services}
    assert 'plan_grasp' in services and 'get_parameters' in services
    assert not services & {'change_state', 'get_state', 'get_available_transitions'}
    assert graph.node.lifecycle_state == 'active'
    assert graph.plan(face_indices=PAPER_FACES).success
    assert State.PRIMARY_STATE_ACTIVE == 3  # the plain node is the managed node's active state


def test_list_faces_of_an_unavailable_node_names_the_state(planner_graph):
    graph = planner_graph(overrides=[MANAGED], subscribe=False)
    response = graph.call(ListFaces, 'list_faces', ListFaces.Request())
    assert not response.success and 'unconfigured' in response.message
