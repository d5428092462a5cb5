"""The grasp_planner node as a whole, in this process: Example 1, the library, the CLI and the node agreeing,
request overrides, bad requests, list_faces, ranked grasps, concurrency and shutdown.

Launch-free and mock-free on the ROS side (shaped like rclpy's own test_client.py): each test gets a
private rclpy.Context, the node and a client node on one executor (the ``planner_graph`` and ``ros``
fixtures of ``conftest.py``), ``call_async`` then ``spin_until_future_complete``, and everything is
destroyed in the fixture's teardown.
"""

import json
import math
import os

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from formclosure_interfaces.srv import ListFaces, PlanGrasp
from geometry_msgs.msg import PoseArray
from rcl_interfaces.srv import GetParameters
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from scipy.spatial.transform import Rotation

from formclosure_ros.cli.plan import main as cli_main
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.planning.ranked import distinct
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.ros.diagnostics import key_values_dict
from formclosure_ros.ros.meshes import MeshCache
from formclosure_ros.ros.publishers import POSES_QOS
from formclosure_ros.solver.verification import grasp_problems

from node_testing import (FORM_CLOSURE, INFEASIBLE, INVALID_REQUEST, NOT_FOUND, PAPER_FACES, PAPER_PARAMETERS,
                          ROOT, SERVICE, TIMEOUT, positions, xyz)

CUBE_NORMALS = [(1, 0, 0), (0, 1, 0), (0, 0, 1), (0, -1, 0), (-1, 0, 0), (0, 0, -1)]


def _statuses(diagnostics):
    assert all(len(array.status) == 1 for array in diagnostics)
    return [array.status[0] for array in diagnostics]


def _iteration_and_final(harness):
    statuses = _statuses(harness.diagnostics)
    values = [key_values_dict(s) for s in statuses]
    iterations = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'false']
    finals = [(s, v) for s, v in zip(statuses, values) if v['final'] == 'true']
    return iterations, finals


# -- the paper's Example 1 and the defaults ----------------------------------------------------------------

def test_example1_on_the_papers_faces_with_the_default_parameters(ros, cube, paper_points):
    response = ros.plan(face_indices=PAPER_FACES)
    assert response.success and response.status == FORM_CLOSURE, response.message
    assert response.termination_reason == 'form_closure'
    np.testing.assert_allclose(positions(response.fingertip_poses), paper_points, atol=1e-3)
    assert response.fingertip_poses.header.frame_id == 'grasped_object'
    assert list(response.face_indices) == PAPER_FACES
    assert response.iterations == 0 and response.starts_used == 1
    assert len(response.distance_history) == 1 and response.distance_difference < 0
    # The default torque scale is auto: 1 / characteristic length.
    assert response.epsilon > 0 and response.torque_scale == pytest.approx(1.0 / cube.characteristic_length)
    assert response.planning_time > 0
    stamp = response.fingertip_poses.header.stamp
    assert stamp.sec > 0
    for pose, face in zip(response.fingertip_poses.poses, response.face_indices):
        q = pose.orientation
        z_axis = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()[:, 2]
        np.testing.assert_allclose(z_axis, -np.array(CUBE_NORMALS[face]), atol=1e-9)  # inward normal

    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.OK
    assert finals[0][0].name == 'grasp_planner: plan_grasp'
    assert finals[0][0].hardware_id.endswith('share/formclosure_ros/meshes/example1_cube.obj')
    assert ros.spin_until(lambda: len(ros.poses) == len(response.distance_history) + 1)
    np.testing.assert_allclose(positions(ros.poses[-1]), positions(response.fingertip_poses))

    # Transient local: a subscriber created after the plan still receives the last grasp.
    late = []
    ros.client_node.create_subscription(PoseArray, SERVICE + 'fingertip_poses', late.append, POSES_QOS)
    assert ros.spin_until(lambda: len(late) == 1)
    np.testing.assert_allclose(positions(late[0]), positions(response.fingertip_poses))
    assert late[0].header.frame_id == 'grasped_object'


def test_example1_from_the_papers_random_points_with_the_paper_preset(planner_graph, cube_path,
                                                                      paper_random_start):
    graph = planner_graph(overrides=[*PAPER_PARAMETERS, Parameter('frame_id', value='cube_link')])
    response = graph.plan(mesh_path=str(cube_path), face_indices=PAPER_FACES, points=paper_random_start)
    assert response.success and response.status == FORM_CLOSURE, response.message
    assert response.iterations == 9 and response.torque_scale == 1.0  # as the library and the CLI give
    assert response.fingertip_poses.header.frame_id == 'cube_link'
    assert response.distance_history[0] > 0 > response.distance_history[-1]
    assert response.distance_difference == response.distance_history[-1]

    graph.drain()
    iterations, finals = _iteration_and_final(graph)
    assert len(iterations) == len(response.distance_history) == response.iterations + 1
    for n, (status, values) in enumerate(iterations):
        assert status.level == DiagnosticStatus.OK
        assert status.hardware_id == str(cube_path)
        for key in ('iteration', 'start', 'distance_difference', 'po', 'pq', 'lp_value', 'step_size',
                    'qp_status', 'closure_status', 'form_closure'):
            assert key in values, key
        assert int(values['iteration']) == n
        assert float(values['distance_difference']) == pytest.approx(response.distance_history[n])
    assert [v['form_closure'] for _, v in iterations] == ['false'] * response.iterations + ['true']
    assert [v['closure_status'] for _, v in iterations][-1] == 'form_closure'
    assert float(iterations[1][1]['step_size']) == 0.5
    assert finals[0][0].level == DiagnosticStatus.OK
    # One PoseArray per iteration, then the final grasp; the first is the given start.
    assert graph.spin_until(lambda: len(graph.poses) == len(response.distance_history) + 1)
    np.testing.assert_allclose(positions(graph.poses[0]), paper_random_start, atol=1e-9)
    assert all(p.header.frame_id == 'cube_link' for p in graph.poses)


def test_library_cli_and_node_give_the_same_grasp_with_no_overrides(planner_graph, cube_path, capsys):
    """One request, no overrides, three ways in: the same faces and points (defaults are shared)."""
    ros = planner_graph(overrides=[Parameter('ascent_patience', value=PlanOptions().ascent_patience)])
    library = plan_grasp(load_object(cube_path), None, PlanOptions())
    assert cli_main([str(cube_path), '--json']) == 0
    cli = json.loads(capsys.readouterr().out)
    node = ros.plan()  # the node's default mesh is this cube, its default face_indices empty
    assert library.success and cli['form_closure'] and node.success, node.message
    assert list(library.face_indices) == cli['face_indices'] == list(node.face_indices)
    np.testing.assert_allclose(cli['contact_points'], library.contact_points, atol=1e-12)
    np.testing.assert_allclose(positions(node.fingertip_poses), library.contact_points, atol=1e-12)
    assert cli['epsilon'] == pytest.approx(library.epsilon) == pytest.approx(node.epsilon)
    assert 'chosen automatically' in node.message
    # one message everywhere, and it states the answer's own counts (once, the best face set's)
    assert node.message == cli['message'] == library.message
    assert f'after {node.iterations} iteration(s) from {node.starts_used} start(s)' in node.message
    assert node.message.count('start(s)') == 1 and node.starts_used > 1


def test_request_fields_override_the_parameters(ros, paper_random_start):
    assert ros.set_parameter('face_indices', [0, 1, 2]).successful
    assert ros.plan().status == INFEASIBLE                        # the parameter's faces
    assert ros.plan(face_indices=PAPER_FACES).status == FORM_CLOSURE  # the request's faces

    assert ros.set_parameter('face_indices', PAPER_FACES).successful
    default_mu = ros.plan()
    request_mu = ros.plan(friction_coefficient=0.3, cone_edges=6)
    assert request_mu.success and request_mu.epsilon != pytest.approx(default_mu.epsilon)
    assert ros.set_parameter('friction_coefficient', 0.3).successful
    assert ros.set_parameter('cone_edges', 6).successful
    assert ros.plan().epsilon == pytest.approx(request_mu.epsilon)  # the same mu, from the parameters

    assert ros.set_parameter('search_method', 'paper').successful
    assert ros.set_parameter('max_restarts', 0).successful
    ros.clear()
    capped = ros.plan(max_iterations=2, step_size=0.25, friction_coefficient=0.1, cone_edges=8,
                      points=paper_random_start)
    assert capped.status == NOT_FOUND and not capped.success
    assert capped.termination_reason == 'iteration_limit' and capped.iterations == 2
    assert len(capped.fingertip_poses.poses) == 4  # the best grasp found
    ros.drain()
    _, finals = _iteration_and_final(ros)
    assert finals[-1][0].level == DiagnosticStatus.WARN


# -- bad requests and other outcomes -----------------------------------------------------------------------

ON_FACES = [(2.0, 0, 0), (0, 2.0, 0), (0, 0, 2.0), (0, -2.0, 0)]
# request fields -> text the message must contain; {tmp} is a scratch directory.
BAD_REQUESTS = {
    'missing file': (dict(mesh_path='{tmp}/missing.obj'), 'not found'),
    'not a mesh': (dict(mesh_path='{tmp}/notes.stl'), 'notes.stl'),
    'directory': (dict(mesh_path='{tmp}'), 'directory'),
    'unknown package': (dict(mesh_path='package://no_such_package_here/cube.obj'), 'no_such_package_here'),
    'unparsable URI': (dict(mesh_path='file://[unclosed/x.obj'), 'cannot parse mesh URI'),
    'a FIFO': (dict(mesh_path='{tmp}/fifo.stl'), 'not a regular file (a FIFO)'),
    'compressed': (dict(mesh_path='{tmp}/part.stl.bz2'), 'compressed'),
    'truncated STL': (dict(mesh_path='{tmp}/truncated.stl'), 'not a complete binary STL'),
    'STL header claiming 10^9 triangles': (dict(mesh_path='{tmp}/lying.stl'), 'header says 1000000000'),
    'NaN vertex': (dict(mesh_path='{tmp}/nan.obj'), 'non-finite vertex'),
    'empty file': (dict(mesh_path='{tmp}/empty.stl'), 'no triangles'),
    'out of the share directory': (dict(mesh_path='package://formclosure_ros/../../../../etc/passwd'),
                                   'leaves the share directory'),
    '10,000 fingers': (dict(face_indices=list(range(10_000))), 'max_fingers = 32'),
    'too many wrenches': (dict(cone_edges=64), 'max_wrenches'),
    'face out of range': (dict(face_indices=[0, 1, 2, 9]), 'face index 9 out of range'),
    'negative face': (dict(face_indices=[0, 1, -1]), 'face_indices'),
    'two faces': (dict(face_indices=[0, 1]), 'at least 3'),
    'negative mu': (dict(friction_coefficient=-1.0), 'friction_coefficient'),
    'nan mu': (dict(friction_coefficient=math.nan), 'friction_coefficient'),
    'negative step': (dict(step_size=-0.5), 'step_size'),
    'two cone edges': (dict(cone_edges=2), 'cone_edges'),
    'too few points': (dict(face_indices=PAPER_FACES, points=ON_FACES[:3]),
                       '3 initial point(s) given for 4 faces'),
    'point off its face': (dict(face_indices=PAPER_FACES, points=[(5.0, 0, 0)] + ON_FACES[1:]), 'off face 0'),
    'nan point': (dict(face_indices=PAPER_FACES, points=[(math.nan, 0, 0)] + ON_FACES[1:]), 'finite'),
    'points without faces': (dict(points=ON_FACES), 'face_indices'),
}


def _write_broken_meshes(directory):
    import struct

    import trimesh
    stl = trimesh.creation.box((1, 1, 1)).export(file_type='stl')  # binary: 84 + 12 x 50 bytes
    (directory / 'truncated.stl').write_bytes(stl[:-30])
    (directory / 'lying.stl').write_bytes(stl[:80] + struct.pack('<I', 10 ** 9) + stl[84:])
    (directory / 'nan.obj').write_text('v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\n'
                                       'f 2 4 3\n')
    (directory / 'empty.stl').write_bytes(b'')


@pytest.mark.parametrize('case', sorted(BAD_REQUESTS))
def test_a_bad_request_is_answered_and_the_next_one_served(ros, tmp_path, case):
    (tmp_path / 'notes.stl').write_text('this is not a mesh\n')
    (tmp_path / 'part.stl.bz2').write_bytes(b'BZh9')
    _write_broken_meshes(tmp_path)
    os.mkfifo(tmp_path / 'fifo.stl')  # a read of it would block forever
    fields, words = BAD_REQUESTS[case]
    if 'mesh_path' in fields:
        fields = dict(fields, mesh_path=fields['mesh_path'].format(tmp=tmp_path))
    response = ros.plan(**fields)
    assert response.status == INVALID_REQUEST and not response.success, response.message
    assert words in response.message, response.message
    assert str(ROOT / 'install') not in response.message  # no install paths in answers
    assert response.termination_reason == 'invalid_request'
    assert response.iterations == 0 and len(response.fingertip_poses.poses) == 0
    assert all(math.isfinite(x) for x in (response.distance_difference, response.epsilon,
                                          response.torque_scale, response.planning_time))
    ros.drain()
    statuses = _statuses(ros.diagnostics)
    assert len(statuses) == 1 and statuses[0].level == DiagnosticStatus.ERROR
    assert words in statuses[0].message
    assert ros.poses == []
    assert ros.plan().status == FORM_CLOSURE


def test_automatic_faces(ros):
    assert ros.set_parameter('ascent_patience', 4).successful   # with the epsilon ascent's records
    assert ros.set_parameter('finger_count', 3).successful
    assert ros.set_parameter('friction_coefficient', 0.3).successful
    response = ros.plan()
    assert response.success, response.message
    assert len(set(response.face_indices)) == 3 and len(response.fingertip_poses.poses) == 3
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    # The history covers every face set tried, one diagnostics message per record, each naming its faces.
    assert len(iterations) == len(response.distance_history) and len(finals) == 1
    assert finals[0][1]['face_indices'] == str(list(response.face_indices))
    tried = {v['face_indices'] for _, v in iterations}
    assert str(list(response.face_indices)) in tried and len(tried) > 1


def test_an_unexpected_exception_is_answered_and_logged(ros):
    def broken_loader(path, **limits):
        raise RuntimeError('disk on fire')

    ros.node.objects.meshes = MeshCache(loader=broken_loader)
    response = ros.plan()
    assert response.status == NOT_FOUND and not response.success
    assert 'disk on fire' in response.message and response.termination_reason == 'error'
    ros.drain()
    assert _statuses(ros.diagnostics)[0].level == DiagnosticStatus.ERROR
    faces = ros.list_faces()
    assert not faces.success and 'disk on fire' in faces.message
    ros.node.objects.meshes = MeshCache()
    assert ros.plan().success


def test_infeasible_faces(ros):
    response = ros.plan(face_indices=[0, 1, 2], friction_coefficient=0.1)
    assert response.status == INFEASIBLE and not response.success
    assert response.termination_reason == 'infeasible' and 'infeasible' in response.message
    assert response.iterations == 0 and len(response.distance_history) <= 1  # at most the initial grasp
    assert all(math.isfinite(d) for d in response.distance_history)
    assert math.isfinite(response.distance_difference)  # 0.0 when nothing was tested, never NaN
    assert list(response.face_indices) == [0, 1, 2] and len(response.fingertip_poses.poses) == 0
    ros.drain()
    iterations, finals = _iteration_and_final(ros)
    assert len(iterations) == len(response.distance_history)
    assert len(finals) == 1 and finals[0][0].level == DiagnosticStatus.WARN
    assert len(ros.poses) == len(response.distance_history)  # no final PoseArray: no grasp


# -- list_faces --------------------------------------------------------------------------------------------

def test_list_faces_of_the_cube(ros, cube_path):
    for mesh_path in ('', str(cube_path)):
        response = ros.list_faces(mesh_path)
        assert response.success, response.message
        assert list(response.indices) == list(range(6))
        normals = [(n.x, n.y, n.z) for n in response.normals]
        np.testing.assert_allclose(normals, CUBE_NORMALS, atol=1e-12)
        centroids = [(c.x, c.y, c.z) for c in response.centroids]
        np.testing.assert_allclose(centroids, 2.0 * np.array(CUBE_NORMALS), atol=1e-12)
        np.testing.assert_allclose(response.areas, [16.0] * 6)
        assert list(response.vertex_counts) == [4] * 6
        assert response.triangles == response.triangles_in_file == 12 and response.triangles_dropped == 0
        assert response.bodies_in_file == 1 and not response.bodies_merged and response.watertight
        assert response.center_of_mass_source == 'volume' and response.characteristic_length > 0
        assert '12 triangles, closed' in response.surface_summary and 'closed' in response.message


def test_list_faces_reports_a_union_and_dropped_triangles(ros, tmp_path):
    """Two overlapping boxes and a duplicated triangle: the union, and what was dropped, are reported."""
    import trimesh
    first = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    second = trimesh.creation.box(extents=(1.0, 2.0, 1.0))
    pieces = trimesh.util.concatenate([first, second])
    pieces = trimesh.Trimesh(pieces.vertices, np.vstack([pieces.faces, pieces.faces[:1]]), process=False)
    path = tmp_path / 'cross.obj'
    pieces.export(path)
    response = ros.list_faces(str(path))
    assert response.success, response.message
    assert response.bodies_in_file == 2 and response.bodies_merged and response.watertight
    assert response.triangles_in_file == 25 and response.triangles_dropped == 1
    assert 'union of 2 closed bodies' in response.surface_summary


def test_list_faces_of_a_missing_file(ros, tmp_path):
    response = ros.list_faces(str(tmp_path / 'missing.stl'))
    assert not response.success and 'not found' in response.message
    assert list(response.indices) == []
    assert ros.list_faces().success


# -- ranked grasps -----------------------------------------------------------------------------------------

def test_max_grasps_gives_distinct_ranked_independently_verified_grasps(ros, cube, cube_path):
    response = ros.plan(max_grasps=4)
    assert response.status == FORM_CLOSURE and len(response.grasps) == 4, response.message
    epsilons = [g.epsilon for g in response.grasps]
    assert epsilons == sorted(epsilons, reverse=True) and '4 of 4 grasps asked' in response.message
    best = response.grasps[0]
    assert best.face_indices.tolist() == response.face_indices.tolist() and best.epsilon == response.epsilon
    np.testing.assert_allclose(xyz(best.contact_points), xyz(response.contact_points))
    options = PlanOptions()
    as_results = [PlanResult('form_closure', '', 'form_closure', face_indices=g.face_indices,
                             contact_points=xyz(g.contact_points), epsilon=g.epsilon,
                             torque_scale=response.torque_scale) for g in response.grasps]
    for k, a in enumerate(as_results):
        assert grasp_problems(cube, a, options) == [], k
        for b in as_results[k + 1:]:
            assert distinct(a, b, options.min_contact_distance * cube.characteristic_length)
    assert all(g.fingertip_poses.header.frame_id == 'grasped_object' for g in response.grasps)
    assert len(ros.plan().grasps) == 1  # the parameter: one


# -- concurrency and shutdown ------------------------------------------------------------------------------

def test_a_long_plan_does_not_freeze_the_node(planner_graph, paper_random_start):
    graph = planner_graph(MultiThreadedExecutor, overrides=[
        *PAPER_PARAMETERS, Parameter('max_planning_time', value=2.0)], subscribe=False)
    graph.client(ListFaces, 'list_faces')
    graph.client(GetParameters, 'get_parameters')
    plan = graph.plan_async(face_indices=PAPER_FACES, points=paper_random_start, step_size=1e-4,
                            max_iterations=100000)
    graph.spin_until(lambda: graph.node.meshes.hits + graph.node.meshes.loads > 0, timeout=1.0)
    for _ in range(3):
        assert graph.list_faces().success
        assert graph.get_parameter('search_method') == 'paper'
    # A parameter set during the plan does not change it: the request took a snapshot.
    assert graph.set_parameter('frame_id', 'changed_during_the_plan').successful
    assert not plan.done(), 'the plan ended before the other services were answered'
    graph.executor.spin_until_future_complete(plan, timeout_sec=TIMEOUT)
    response = plan.result()
    assert response.status == NOT_FOUND and response.termination_reason == 'time_limit'
    assert response.fingertip_poses.header.frame_id == 'grasped_object'
    assert response.planning_time >= 2.0  # a time-limited plan cannot end before its limit


def test_eight_clients_at_once_are_all_answered(planner_graph, tmp_path):
    """8 client nodes send plans (good and bad) and face lists at once; every call is answered right."""
    graph = planner_graph(MultiThreadedExecutor, subscribe=False)
    (tmp_path / 'junk.stl').write_text('not a mesh\n')
    clients = []
    for k in range(8):
        node = rclpy.create_node(f'client_{k}', context=graph.context)
        graph.executor.add_node(node)
        graph.nodes.append(node)
        clients.append((node.create_client(PlanGrasp, SERVICE + 'plan_grasp'),
                        node.create_client(ListFaces, SERVICE + 'list_faces')))
    for plan, faces in clients:
        assert plan.wait_for_service(timeout_sec=TIMEOUT) and faces.wait_for_service(timeout_sec=TIMEOUT)
    futures = []
    for k, (plan, faces) in enumerate(clients):
        bad = k % 3 == 2
        request = PlanGrasp.Request(mesh_path=str(tmp_path / 'junk.stl')) if bad else PlanGrasp.Request()
        futures.append(('bad' if bad else 'good', plan.call_async(request)))
        futures.append(('faces', faces.call_async(ListFaces.Request())))
    assert graph.spin_until(lambda: all(f.done() for _, f in futures), timeout=60.0)
    for kind, future in futures:
        response = future.result()
        if kind == 'good':
            assert response.status == FORM_CLOSURE, response.message
        elif kind == 'bad':
            assert response.status == INVALID_REQUEST and 'junk.stl' in response.message
        else:
            assert response.success and len(response.indices) == 6


def test_shutdown_stops_list_faces_in_a_mesh_clean_up(ros, tmp_path):
    """~/list_faces of a mesh of 250 boxes in a row across gaps (a clean-up of about half a second here)
    is stopped by the node's shutdown cancel and answered with the reason."""
    import threading

    import trimesh

    from formclosure_ros.benchmarks.pieces_benchmark import boxes as boxes_in_a_row
    boxes = tmp_path / 'boxes.obj'  # text: the gaps of 1e-5 survive (a float32 STL closes them)
    trimesh.Trimesh(*boxes_in_a_row(250, 1.0 + 1e-5), process=False).export(boxes)
    timer = threading.Timer(0.1, ros.node.cancel_plans)
    timer.start()
    try:
        listed = ros.list_faces(str(boxes))
    finally:
        timer.cancel()
    assert not listed.success and 'clean-up was stopped (cancelled)' in listed.message, listed.message
    assert len(ros.node.meshes) == 0
