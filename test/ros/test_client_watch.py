"""The client watch (``ros/client_watch.py``): a plan whose clients have all gone stops, one with a client
left does not.
"""

import rclpy
from formclosure_interfaces.srv import PlanGrasp
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter

from node_testing import LONG_PLAN, PAPER_FACES, PAPER_PARAMETERS, TIMEOUT, plan_request


def test_a_plan_whose_clients_have_all_gone_is_stopped(planner_graph, paper_random_start):
    """The only client of a 60 s plan leaves: the plan stops within the watch period, and the node
    serves the next request at once."""
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=60.0)], subscribe=False)
    leaving = rclpy.create_node('leaving_client', context=graph.context)
    graph.executor.add_node(leaving)
    client = leaving.create_client(PlanGrasp, '/grasp_planner/plan_grasp')
    assert client.wait_for_service(timeout_sec=TIMEOUT)
    client.call_async(plan_request(paper_random_start, **LONG_PLAN))
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 1, timeout=TIMEOUT)
    assert not graph.spin_until(lambda: graph.node.plans_in_flight() == 0, timeout=1.0)  # it is running
    graph.executor.remove_node(leaving)
    leaving.destroy_node()
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 0, timeout=TIMEOUT), \
        'the plan kept running after its client had gone'
    assert graph.plan(face_indices=PAPER_FACES).success


def test_a_plan_is_not_stopped_while_a_client_that_may_have_sent_it_stays(planner_graph, paper_random_start):
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=1.5)], subscribe=False)
    staying = graph.client(PlanGrasp, 'plan_grasp')  # a second client of the service, present throughout
    leaving = rclpy.create_node('leaving_client', context=graph.context)
    client = leaving.create_client(PlanGrasp, '/grasp_planner/plan_grasp')
    assert client.wait_for_service(timeout_sec=TIMEOUT) and staying.service_is_ready()
    plan = staying.call_async(plan_request(paper_random_start, **LONG_PLAN))
    assert graph.spin_until(lambda: graph.node.plans_in_flight() == 1, timeout=TIMEOUT)
    leaving.destroy_node()
    graph.executor.spin_until_future_complete(plan, timeout_sec=TIMEOUT)
    assert plan.result().termination_reason == 'time_limit'  # answered, not stopped
