"""A scene and options in the request (PlanGrasp, ComputeGrasp): the node plans on the admissible contacts,
with the scene given in object_pose's frame, and refuses bad options with the parameters' own reasons."""

import numpy as np
import trimesh
from formclosure_interfaces.msg import CollisionObject
from geometry_msgs.msg import Pose, PoseStamped
from rclpy.parameter import Parameter
from shape_msgs.msg import Plane, SolidPrimitive

from node_testing import INVALID_REQUEST, mesh_msg, xyz

HALF = (0.06, 0.04, 0.025)   # the box's half extents


def _box(tmp_path):
    path = tmp_path / 'box.stl'
    trimesh.creation.box(extents=[2 * h for h in HALF]).export(path)
    return str(path)


def _options(**values):
    return [Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]


def test_a_support_plane_and_fingertip_options_in_the_request(ros, tmp_path):
    box = _box(tmp_path)
    options = _options(friction_coefficient=0.5, max_grasps=4, fingertip_radius=0.005,
                       approach_distance=0.03)
    plain = ros.plan(mesh_path=box, options=_options(friction_coefficient=0.5, max_grasps=4))
    assert plain.success and min(xyz(g.contact_points)[:, 2].min() for g in plain.grasps) < -HALF[2] + 1e-9
    answer = ros.plan(mesh_path=box, options=options, support_planes=[Plane(coef=[0.0, 0.0, 1.0, HALF[2]])])
    assert answer.success, answer.message
    assert len(answer.grasps) == 4 and 'of the surface admissible' in answer.message
    assert min(xyz(g.contact_points)[:, 2].min() for g in answer.grasps) >= -HALF[2] + 0.005 - 1e-9
    fingertips = xyz([p.position for p in answer.fingertip_poses.poses])   # this request's radius
    assert np.allclose(np.linalg.norm(fingertips - xyz(answer.contact_points), axis=1), 0.005)
    assert ros.get_parameter('fingertip_radius') == 0.0                    # the node's is untouched


def test_the_scene_is_in_object_pose_s_frame(ros, tmp_path):
    """The box turned a half turn about x in a world frame: the world's table under it is, in the mesh's
    frame, at z = +0.025; and a wall at world x = 0.08 keeps every fingertip off the face there."""
    pose = PoseStamped()
    pose.header.frame_id = 'world'
    pose.pose.position.z = 0.5
    pose.pose.orientation.x, pose.pose.orientation.w = 1.0, 0.0           # z -> -z, y -> -y
    slab = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.01, 0.3, 0.3])
    wall = CollisionObject(id='wall', pose=Pose(), primitives=[slab])
    wall.pose.position.x, wall.pose.position.z = 0.08, 0.5
    answer = ros.plan(mesh_path=_box(tmp_path), object_pose=pose, collision_objects=[wall],
                      support_planes=[Plane(coef=[0.0, 0.0, 1.0, -(0.5 - HALF[2])])],
                      options=_options(friction_coefficient=0.5, max_grasps=3, fingertip_radius=0.005,
                                       approach_distance=0.03))
    assert answer.success, answer.message
    for grasp in answer.grasps:
        world = xyz(grasp.contact_points)   # the answer is in object_pose's frame
        assert world[:, 2].min() >= 0.5 - HALF[2] + 0.005 - 1e-9   # the fingertip above the table
        assert world[:, 0].max() < HALF[0] - 1e-9                  # none on the face by the wall


def test_a_goal_takes_the_scene_and_options_too(ros, tmp_path):
    handle = ros.send_goal(mesh_path=_box(tmp_path), support_planes=[Plane(coef=[0.0, 0.0, 1.0, HALF[2]])],
                           options=_options(friction_coefficient=0.5, fingertip_radius=0.004))
    assert handle.accepted
    _, result = ros.goal_result(handle)
    assert result.success and xyz(result.contact_points)[:, 2].min() > -HALF[2] + 0.004


def test_bad_options_and_shapes_are_refused_with_the_reason(ros, tmp_path):
    box = _box(tmp_path)
    cases = [
        (dict(options=_options(friction_coefficient=0.0)), 'friction_coefficient'),
        (dict(options=_options(frame_id='world')), "'frame_id' is a node parameter"),
        (dict(options=_options(no_such_option=1)), "'no_such_option' is not an option"),
        (dict(options=_options(fingertip_radius='big')), 'fingertip_radius'),
        (dict(options=_options(finger_count=4) * 2), 'given twice'),
        (dict(options=_options(max_wrenches=100000)), "'max_wrenches' is a limit of the node's"),
        (dict(support_planes=[Plane(coef=[0.0, 0.0, 0.0, 1.0])]), 'support_planes[0]'),
        (dict(collision_objects=[CollisionObject(id='w', primitives=[
            SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[1.0])])]),
         "collision_objects[0] ('w'): a box has 3 positive dimensions"),
    ]
    big = trimesh.creation.icosphere(3)   # 1280 triangles: the scene's meshes are held to max_triangles
    heavy = CollisionObject(id='big', meshes=[mesh_msg(big.vertices, big.faces)])
    cases.append((dict(collision_objects=[heavy]),
                  'their meshes have 1280 triangles, more than max_triangles = 1000'))
    assert ros.set_parameter('max_triangles', 1000).successful
    for fields, words in cases:
        answer = ros.plan(mesh_path=box, **fields)
        assert answer.status == INVALID_REQUEST and words in answer.message, (words, answer.message)
    assert ros.plan(mesh_path=box).success    # and it keeps serving
