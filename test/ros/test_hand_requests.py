"""A hand on the node (``hand_description``, ``fingertip_links``, ...): every grasp of the answer carries
moveit_msgs/Grasp's fields, placed in object_pose's frame, and a hand that cannot be loaded is refused
when set, with the reason, the old value kept."""

import pathlib

import numpy as np
import pinocchio as pin
import trimesh
from geometry_msgs.msg import Pose, PoseStamped
from rclpy.parameter import Parameter

from node_testing import INVALID_REQUEST, xyz

URDF = pathlib.Path(__file__).resolve().parents[2] / 'hands' / 'three_finger_hand.urdf'
TIPS = ['finger0_tip', 'finger1_tip', 'finger2_tip']
RADIUS = 0.009


def _options(**values):
    return [Parameter(name, value=value).to_parameter_msg() for name, value in values.items()]


def test_a_hand_grasp_answered_in_the_requests_frame(planner_graph, tmp_path):
    box = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.06, 0.05, 0.08)).export(box)
    ros = planner_graph(overrides=[Parameter('hand_description', value=str(URDF)),
                                   Parameter('fingertip_links', value=TIPS),
                                   Parameter('fingertip_radius', value=RADIUS)])
    pose = PoseStamped()
    pose.header.frame_id = 'world'
    pose.pose = Pose()
    pose.pose.position.x = 0.6
    answer = ros.plan(mesh_path=str(box), object_pose=pose,
                      options=_options(friction_coefficient=0.5, max_grasps=2, max_planning_time=5.0))
    assert answer.success, answer.message
    assert 'closing(s) of the hand' in answer.message
    assert len(answer.rejected_reasons) == len(answer.rejected_counts)
    model = pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())
    data = model.createData()
    for grasp in answer.grasps:
        assert grasp.grasp_pose.header.frame_id == 'world' and list(grasp.finger_links) == TIPS
        names = [model.names[j] for j in range(2, model.njoints)]
        assert list(grasp.grasp_posture.joint_names) == names == list(grasp.pre_grasp_posture.joint_names)
        p, o = grasp.grasp_pose.pose.position, grasp.grasp_pose.pose.orientation
        q = np.concatenate([[p.x, p.y, p.z, o.x, o.y, o.z, o.w], grasp.grasp_posture.points[0].positions])
        pin.framesForwardKinematics(model, data, q)
        centres = np.array([data.oMf[model.getFrameId(t)].translation for t in TIPS])
        fingertips = xyz([f.position for f in grasp.fingertip_poses.poses])   # world: the box at x = 0.6
        assert np.abs(centres - fingertips).max() < 1e-3
        approach = grasp.pre_grasp_approach
        assert approach.direction.header.frame_id == 'world' and approach.desired_distance > 0
        v = approach.direction.vector
        assert abs(np.linalg.norm([v.x, v.y, v.z]) - 1.0) < 1e-6
    # the markers draw the hand at the first grasp's posture: one per link shape of the file, in world
    assert ros.spin_until(lambda: len(ros.markers) >= 1)
    drawn = [m for m in ros.markers[-1].markers if m.ns == 'hand']
    grasp = answer.grasps[0]
    p, o = grasp.grasp_pose.pose.position, grasp.grasp_pose.pose.orientation
    q = np.concatenate([[p.x, p.y, p.z, o.x, o.y, o.z, o.w], grasp.grasp_posture.points[0].positions])
    geometry = pin.buildGeomFromUrdf(model, str(URDF), pin.GeometryType.VISUAL)
    gdata = geometry.createData()
    pin.updateGeometryPlacements(model, data, geometry, gdata, q)
    assert len(drawn) == geometry.ngeoms == 10   # the palm, 9 phalanges (the fingertips have no visual)
    for m, placed in zip(drawn, gdata.oMg):
        assert np.allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], placed.translation)


def test_a_hand_set_one_parameter_at_a_time_on_and_off_and_a_bad_one_refused(ros, tmp_path):
    """As ``ros2 param set`` does it, one parameter at a time: a hand that cannot be loaded is refused
    when set (the old value kept); half a hand is accepted and each request is answered with the
    reason; an edited URDF file is read again."""
    assert ros.set_parameter('fingertip_links', ['nope', 'finger1_tip', 'finger2_tip']).successful
    half = ros.plan()
    assert half.status == INVALID_REQUEST and 'need hand_description' in half.message
    refused = ros.set_parameter('hand_description', str(URDF))
    assert not refused.successful and "no link 'nope'" in refused.reason
    assert ros.get_parameter('hand_description') == ''
    copy = tmp_path / 'hand.urdf'
    copy.write_text(URDF.read_text())
    assert ros.set_parameter('fingertip_links', TIPS).successful
    assert ros.set_parameter('hand_description', str(copy)).successful
    assert ros.set_parameter('fingertip_radius', RADIUS).successful
    box = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.06, 0.05, 0.08)).export(box)
    on = ros.plan(mesh_path=str(box), options=_options(friction_coefficient=0.5, max_planning_time=5.0))
    assert on.success and list(on.grasps[0].finger_links) == TIPS
    copy.write_text(URDF.read_text().replace('finger0_tip', 'finger0_end'))   # the file edited
    edited = ros.plan(mesh_path=str(box))
    assert edited.status == INVALID_REQUEST and "no link 'finger0_tip'" in edited.message
    assert ros.set_parameter('hand_description', '').successful    # off again, in either order
    assert ros.set_parameter('fingertip_links', []).successful
    plain = ros.plan()
    assert plain.success and plain.grasps[0].grasp_pose.header.frame_id == ''   # no hand: empty fields
    assert list(plain.grasps[0].grasp_posture.joint_names) == [] and list(plain.rejected_reasons) == []


def test_a_hand_goal_gets_feedback_and_a_result_with_the_hands_fields(planner_graph, tmp_path):
    box = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.06, 0.05, 0.08)).export(box)
    ros = planner_graph(overrides=[Parameter('hand_description', value=URDF.read_text()),   # the URDF's text
                                   Parameter('fingertip_links', value=TIPS),
                                   Parameter('fingertip_radius', value=RADIUS)])
    feedback = []
    handle = ros.send_goal(feedback=feedback.append, mesh_path=str(box),
                           options=_options(friction_coefficient=0.5, max_planning_time=5.0))
    assert handle.accepted
    status, result = ros.goal_result(handle)
    assert result.success, result.message
    assert list(result.grasps[0].finger_links) == TIPS and result.grasps[0].grasp_pose.header.frame_id
    assert len(result.grasps[0].grasp_posture.points[0].positions) == 9
    assert sum(result.rejected_counts) >= 0 and len(result.rejected_reasons) == len(result.rejected_counts)
    assert any(f.feedback.best_epsilon > 0 for f in feedback)   # the hand's grasps as they are found
