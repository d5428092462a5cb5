"""The node serves the grasp database of formclosure-batch: the answers of a fresh plan, from a lookup."""

import os
import time

import numpy as np
import trimesh
from geometry_msgs.msg import Pose, PoseStamped
from rclpy.parameter import Parameter

from formclosure_ros.catalogue import grasp_database, grasp_rows
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.common.outcomes import PlanStatus, Termination
from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.ros import database_source
from formclosure_ros.solver.verification import grasp_problems

from node_testing import FORM_CLOSURE, xyz


def _grasps(response):
    return [(list(g.face_indices), xyz(g.contact_points).tolist(), g.epsilon) for g in response.grasps]


def _database(tmp_path, mesh_path, **options):
    """A database of one mesh, as ``formclosure-batch --fingers 4 --mu 0.1`` writes it for these options
    (and the test node's ``ascent_patience`` 0)."""
    options = PlanOptions(**{"ascent_patience": 0, **options})
    rows = grasp_rows.object_rows(str(mesh_path), [(options.finger_count, options.friction_coefficient)],
                                  options)
    assert rows[0]['status'] == 'grasp'
    folder = tmp_path / 'grasps'
    grasp_database.write_rows(folder, rows)
    return folder


def _loaded(ros, folder):
    """Wait until the node's source of the database at ``folder`` has read what is there now."""
    source = ros.node.objects.database(str(folder))
    assert source.wait(10.0)
    source.refresh()
    assert source.wait(10.0)
    return source


def test_a_database_answer_is_the_fresh_plan(planner_graph, tmp_path, monkeypatch):
    monkeypatch.setattr(database_source, 'RECHECK_SECONDS', 0.0)
    mesh = tmp_path / 'cylinder.stl'
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(mesh)
    ros = planner_graph()
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    fresh = ros.plan(max_grasps=3)
    assert fresh.status == FORM_CLOSURE and 'grasp database' not in fresh.message
    assert not ros.set_parameter('grasp_database', str(tmp_path / 'grasps')).successful  # no such folder
    (tmp_path / 'grasps').mkdir()
    assert ros.set_parameter('grasp_database', str(tmp_path / 'grasps')).successful
    assert 'grasp database' not in ros.plan(max_grasps=3).message      # not written yet: planned
    _database(tmp_path, mesh, max_grasps=3)                                # the node's options, 3 grasps
    _loaded(ros, tmp_path / 'grasps')
    served = ros.plan(max_grasps=3)
    assert served.status == FORM_CLOSURE and 'from the grasp database' in served.message, served.message
    assert _grasps(served) == _grasps(fresh)
    assert list(served.face_indices) == list(fresh.face_indices) and served.epsilon == fresh.epsilon
    np.testing.assert_array_equal(xyz(served.contact_points), xyz(fresh.contact_points))

    def poses(response):
        return [(p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                 p.orientation.z, p.orientation.w) for p in response.fingertip_poses.poses]
    assert poses(served) == poses(fresh)
    # fewer grasps: the ranking's prefix, the grasps a fresh plan of as many ranks first
    for count in (1, 2):
        prefix = ros.plan(max_grasps=count)
        assert 'from the grasp database' in prefix.message and 'asked for 3' in prefix.message, prefix.message
        assert _grasps(prefix) == _grasps(fresh)[:count]
        assert [g.epsilon for g in prefix.grasps] == sorted((g.epsilon for g in prefix.grasps), reverse=True)
    # more grasps or other options: planned, and the message says which option differed
    more = ros.plan(max_grasps=4)
    assert 'from the grasp database' not in more.message
    assert 'max_grasps 4 (it holds 3)' in more.message, more.message
    other = ros.plan(max_grasps=3, friction_coefficient=0.3)
    assert 'friction_coefficient 0.3 (it holds 0.1)' in other.message, other.message
    # explicit faces are planned as before, without a word of the database
    assert 'grasp database' not in ros.plan(max_grasps=3, face_indices=list(fresh.face_indices)).message


def test_the_node_says_what_its_database_holds(planner_graph, tmp_path, capfd):
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    folder = _database(tmp_path, mesh)
    second = tmp_path / 'cylinder.stl'
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(second)
    for options in ({}, {'friction_coefficient': 0.5}):
        rows = grasp_rows.object_rows(str(second), [(4, options.get('friction_coefficient', 0.1))],
                                      PlanOptions(ascent_patience=0, **options))
        grasp_database.write_rows(folder, rows)
    ros = planner_graph(overrides=[Parameter('grasp_database', value=str(folder))], subscribe=False)
    _loaded(ros, folder)
    line = ros.node.objects.current_database.describe()
    assert f'grasp database {folder}: 2 mesh(es), 2 option set(s), 3 (mesh, options) key(s)' in line, line
    assert 'in 3 part(s)' in line
    assert line in capfd.readouterr().err  # logged when the node read it, at start-up


def test_a_database_answer_follows_the_object_pose(planner_graph, tmp_path):
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    folder = _database(tmp_path, mesh)
    ros = planner_graph(overrides=[])
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(folder)).successful
    _loaded(ros, folder)
    pose = PoseStamped(pose=Pose())
    pose.header.frame_id = 'world'
    pose.pose.position.x, pose.pose.orientation.z, pose.pose.orientation.w = 0.6, np.sqrt(0.5), np.sqrt(0.5)
    t0 = time.perf_counter()
    placed = ros.plan(object_pose=pose)
    assert time.perf_counter() - t0 < 5.0
    assert 'from the grasp database' in placed.message and placed.fingertip_poses.header.frame_id == 'world'
    local = ros.plan()
    assert 'from the grasp database' in local.message
    turned = xyz(local.contact_points) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T + [0.6, 0, 0]
    np.testing.assert_allclose(xyz(placed.contact_points), turned, atol=1e-12)


def test_a_mesh_rewritten_in_place_is_not_answered_from_the_old_rows(planner_graph, tmp_path):
    """Same inode, size and mtime (cp -p, rsync --inplace -t): the ctime tells the file changed."""
    mesh = tmp_path / 'part.stl'
    trimesh.creation.cylinder(0.03, 0.12, sections=10).export(mesh)
    folder = _database(tmp_path, mesh)
    ros = planner_graph()
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(folder)).successful
    _loaded(ros, folder)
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


def test_a_slow_load_does_not_hold_up_a_request(planner_graph, tmp_path, held_part_reads):
    """While the database is read (held up here until released), a request is planned afresh and answered;
    once the read is done, the next one is answered from it."""
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    folder = _database(tmp_path, mesh)
    started, release = held_part_reads
    ros = planner_graph(overrides=[])
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(folder)).successful  # starts the load, held in read_part
    try:
        planned = ros.plan()
        assert started.wait(5.0) and ros.node.objects.database(str(folder)).loading
        assert planned.status == FORM_CLOSURE and 'grasp database' not in planned.message
        again = ros.plan()
        assert ros.node.objects.database(str(folder)).loading and 'grasp database' not in again.message
    finally:
        release.set()
    _loaded(ros, folder)
    assert 'from the grasp database' in ros.plan().message


def _craft(tmp_path, mesh, name, craft):
    """A database of ``mesh`` whose best row ``craft`` changed."""
    options = PlanOptions(ascent_patience=0)
    rows = grasp_rows.object_rows(str(mesh), [(options.finger_count, options.friction_coefficient)], options)
    craft(rows[0])
    grasp_database.write_rows(tmp_path / name, rows)
    return tmp_path / name


def test_crafted_rows_are_never_served(planner_graph, tmp_path):
    """Contacts far away with a big epsilon, a null face index: the node plans afresh (a verified grasp)
    and logs why; the warning names the part and the row."""
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)

    def far(row):
        row['contact_points'] = [[100.0, 100.0, 100.0]] * len(row['contact_points'])
        row['epsilon'] = 9.99

    def null_face(row):
        row['face_indices'] = [None, *row['face_indices'][1:]]

    ros = planner_graph(overrides=[])
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    obj = load_object(str(mesh))
    for craft in (far, null_face):
        folder = _craft(tmp_path, mesh, craft.__name__, craft)
        assert ros.set_parameter('grasp_database', str(folder)).successful
        source = _loaded(ros, folder)
        answer = ros.plan()
        assert answer.status == FORM_CLOSURE, answer.message
        assert 'from the grasp database' not in answer.message
        assert 'failed a check' in answer.message, answer.message
        claimed = PlanResult(PlanStatus.FORM_CLOSURE, '', Termination.FORM_CLOSURE,
                             face_indices=tuple(answer.face_indices),
                             contact_points=xyz(answer.contact_points),
                             torque_scale=PlanOptions().torque_scale_for(obj.characteristic_length))
        assert grasp_problems(obj, claimed, PlanOptions()) == []
        assert answer.epsilon < 1.0
        part = next(folder.glob('part-*.parquet')).name
        assert any(part in w and 'row 0' in w for w in source.warnings), list(source.warnings)


def test_the_database_is_read_from_start_up_and_closed_with_the_node(planner_graph, tmp_path):
    """With the parameter given at start-up the database is read at once, so that the first request is
    answered from it; destroying the node stops its reader."""
    from rclpy.parameter import Parameter
    mesh = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.1, 0.06, 0.04)).export(mesh)
    folder = _database(tmp_path, mesh)
    ros = planner_graph(overrides=[Parameter('mesh_path', value=str(mesh)),
                                   Parameter('grasp_database', value=str(folder))])
    source = ros.node.objects.current_database
    assert source is not None and source.path == str(folder)    # made at start-up, not by a request
    assert source.wait(10.0) and len(source) > 0
    answer = ros.plan()
    assert answer.status == FORM_CLOSURE and 'from the grasp database' in answer.message, answer.message
    ros.node.destroy_node()
    assert source._stop.is_set() and not source.loading


def test_a_database_of_a_scaled_mesh_answers_requests_of_that_scale_only(
        planner_graph, tmp_path, monkeypatch):
    monkeypatch.setattr(database_source, 'RECHECK_SECONDS', 0.0)
    mesh = tmp_path / 'cylinder_mm.stl'
    trimesh.creation.cylinder(30.0, 120.0, sections=10).export(mesh)          # millimetres
    options = PlanOptions(max_grasps=2, ascent_patience=0)
    load = grasp_rows.load_key(mesh_scale=[0.001])
    rows = grasp_rows.object_rows(str(mesh), [(options.finger_count, options.friction_coefficient)],
                                  options, load=load)
    assert rows[0]['status'] == 'grasp'
    assert np.abs(np.asarray(rows[0]['contact_points'], dtype=float)).max() < 0.1   # metres
    assert {r['options_hash'] for r in rows} == {grasp_rows.options_hash(options, load)}
    assert grasp_rows.options_hash(options, grasp_rows.load_key()) == grasp_rows.options_hash(options)
    grasp_database.write_rows(tmp_path / 'grasps', rows)
    ros = planner_graph()
    assert ros.set_parameter('mesh_path', str(mesh)).successful
    assert ros.set_parameter('grasp_database', str(tmp_path / 'grasps')).successful
    _loaded(ros, tmp_path / 'grasps')
    scaled = ros.plan(max_grasps=2, mesh_scale=[0.001])
    assert scaled.success and 'from the grasp database' in scaled.message, scaled.message
    unscaled = ros.plan(max_grasps=2)
    assert unscaled.success and 'from the grasp database' not in unscaled.message   # another object: planned
    assert 'mesh_scale 1 (it holds 0.001 0.001 0.001)' in unscaled.message, unscaled.message
    assert np.allclose(xyz(unscaled.contact_points) * 0.001, xyz(scaled.contact_points), atol=1e-6)
