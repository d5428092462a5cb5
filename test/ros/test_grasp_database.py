"""The node serves the grasp database of formclosure-batch: the answers of a fresh plan, from a lookup."""

import os
import time

import numpy as np
import trimesh
from formclosure_interfaces.srv import PlanGrasp
from geometry_msgs.msg import Pose, PoseStamped

from formclosure_ros.beyond import catalogue, grasp_db
from formclosure_ros.core.options import PlanOptions
from formclosure_ros.ros import grasp_database

FORM_CLOSURE = PlanGrasp.Response.FORM_CLOSURE


def _xyz(points):
    return np.array([(p.x, p.y, p.z) for p in points])


def _grasps(response):
    return [(list(g.face_indices), _xyz(g.contact_points).tolist(), g.epsilon) for g in response.grasps]


def _database(tmp_path, mesh_path, **options):
    """A database of one mesh, as ``formclosure-batch --fingers 4 --mu 0.1`` writes it for these options."""
    options = PlanOptions(**options)
    rows = catalogue.object_rows(str(mesh_path), [(options.finger_count, options.friction_coefficient)],
                                 options)
    assert rows[0]['status'] == 'grasp'
    folder = tmp_path / 'grasps'
    grasp_db.write_rows(folder, rows)
    return folder


def test_a_database_answer_is_the_fresh_plan(planner_graph, tmp_path, monkeypatch):
    monkeypatch.setattr(grasp_database, 'RECHECK_SECONDS', 0.0)
    mesh = tmp_path / 'cylinder.stl'
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(mesh)
    ros = planner_graph()
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    fresh = ros.plan(max_grasps=3)
    assert fresh.status == FORM_CLOSURE and 'grasp database' not in fresh.message
    assert ros.set_parameter('grasp_database', str(tmp_path / 'grasps')).successful
    assert 'grasp database' not in ros.plan(max_grasps=3).message      # not written yet: planned
    _database(tmp_path, mesh, max_grasps=3)                                # the node's options, 3 grasps
    served = ros.plan(max_grasps=3)
    assert served.status == FORM_CLOSURE and 'from the grasp database' in served.message, served.message
    assert _grasps(served) == _grasps(fresh)
    assert list(served.face_indices) == list(fresh.face_indices) and served.epsilon == fresh.epsilon
    np.testing.assert_array_equal(_xyz(served.contact_points), _xyz(fresh.contact_points))

    def poses(response):
        return [(p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                 p.orientation.z, p.orientation.w) for p in response.fingertip_poses.poses]
    assert poses(served) == poses(fresh)
    # other options, explicit faces or initial points are planned as before
    for fields in (dict(max_grasps=2), dict(max_grasps=3, friction_coefficient=0.3),
                   dict(max_grasps=3, face_indices=list(fresh.face_indices))):
        assert 'grasp database' not in ros.plan(**fields).message, fields


def test_a_database_answer_follows_the_object_pose(planner_graph, tmp_path):
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    folder = _database(tmp_path, mesh)
    ros = planner_graph(overrides=[])
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(folder)).successful
    pose = PoseStamped(pose=Pose())
    pose.header.frame_id = 'world'
    pose.pose.position.x, pose.pose.orientation.z, pose.pose.orientation.w = 0.6, np.sqrt(0.5), np.sqrt(0.5)
    t0 = time.perf_counter()
    placed = ros.plan(object_pose=pose)
    assert time.perf_counter() - t0 < 5.0
    assert 'from the grasp database' in placed.message and placed.fingertip_poses.header.frame_id == 'world'
    local = ros.plan()
    assert 'from the grasp database' in local.message
    turned = _xyz(local.contact_points) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + [0.6, 0, 0]
    np.testing.assert_allclose(_xyz(placed.contact_points), turned, atol=1e-12)


def test_a_mesh_rewritten_in_place_is_not_answered_from_the_old_rows(planner_graph, tmp_path):
    """Same inode, size and mtime (cp -p, rsync --inplace -t): the ctime tells the file changed."""
    mesh = tmp_path / 'part.stl'
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(mesh)
    folder = _database(tmp_path, mesh)
    ros = planner_graph()
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(folder)).successful
    assert 'from the grasp database' in ros.plan().message
    before = os.stat(mesh)
    other = trimesh.creation.cylinder(0.05, 0.02, sections=10).export(file_type='stl')  # as many bytes
    assert len(other) == before.st_size
    time.sleep(0.01)
    with open(mesh, 'r+b') as f:  # the same inode, rewritten
        f.write(other)
    os.utime(mesh, ns=(before.st_atime_ns, before.st_mtime_ns))
    after = os.stat(mesh)
    assert (after.st_ino, after.st_size, after.st_mtime_ns) == \
        (before.st_ino, before.st_size, before.st_mtime_ns)
    answer = ros.plan()
    assert answer.status == FORM_CLOSURE and 'grasp database' not in answer.message, answer.message


def test_a_reload_does_not_hold_up_other_requests(tmp_path, monkeypatch):
    """While one thread reads a changed database, another is answered from the previous contents."""
    import threading

    monkeypatch.setattr(grasp_database, 'RECHECK_SECONDS', 0.0)
    source = grasp_database.DatabaseSource(str(tmp_path / 'grasps'))
    empty = source.database()
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    _database(tmp_path, mesh)
    started, release = threading.Event(), threading.Event()
    real_load = grasp_database.GraspDatabase.load

    def slow_load(path):
        started.set()
        release.wait(5.0)
        return real_load(path)

    monkeypatch.setattr(grasp_database.GraspDatabase, 'load', staticmethod(slow_load))
    loader = threading.Thread(target=source.database)
    loader.start()
    assert started.wait(5.0)
    t0 = time.monotonic()
    assert source.database() is empty and time.monotonic() - t0 < 1.0   # not waiting for the reader
    release.set()
    loader.join(5.0)
    assert len(source.database()) > 0 and source.loads == 2
