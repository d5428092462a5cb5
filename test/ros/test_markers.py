"""The RViz markers of a plan (``ros/markers.py``): the object and the grasp, after a DELETEALL."""

import math

import numpy as np
from visualization_msgs.msg import Marker

from node_testing import INVALID_REQUEST, PAPER_FACES, xyz


def test_markers_show_the_object_and_the_grasp_after_a_deleteall(ros, cube):
    response = ros.plan(face_indices=PAPER_FACES)
    assert response.success
    assert ros.spin_until(lambda: len(ros.markers) >= 1)
    markers = ros.markers[-1].markers
    assert markers[0].action == Marker.DELETEALL
    by_ns = {}
    for m in markers[1:]:
        assert m.action == Marker.ADD and m.header.frame_id == response.fingertip_poses.header.frame_id
        by_ns.setdefault(m.ns, []).append(m)
    assert sorted(by_ns) == ['contacts', 'friction_cones', 'labels', 'normals', 'object']
    (shape,) = by_ns['object']
    assert shape.type == Marker.TRIANGLE_LIST and len(shape.points) == 3 * len(cube.mesh.faces)
    contacts = xyz([m.pose.position for m in by_ns['contacts']])
    np.testing.assert_allclose(contacts, xyz(response.contact_points))
    assert [m.id for m in by_ns['contacts']] == [0, 1, 2, 3]
    assert len({(m.color.r, m.color.g, m.color.b) for m in by_ns['contacts']}) == 4  # a colour per finger
    for j, cone in enumerate(by_ns['friction_cones']):
        assert cone.type == Marker.LINE_LIST and len(cone.points) == 2 * 8  # m = 8 edges from the contact
        ends = xyz(cone.points)
        np.testing.assert_allclose(ends[0::2], np.repeat(contacts[j:j + 1], 8, axis=0))
        outward = ends[1::2] - contacts[j]
        normal = np.asarray(cube.face(PAPER_FACES[j]).normal)
        cosines = outward @ normal / np.linalg.norm(outward, axis=1)
        np.testing.assert_allclose(cosines, 1 / math.sqrt(1 + 0.1 ** 2))  # the cone of mu = 0.1, outside
    for j, arrow in enumerate(by_ns['normals']):
        tail, tip = xyz(arrow.points)
        np.testing.assert_allclose(tip, contacts[j])  # pointing inward, ending at the contact
        np.testing.assert_allclose((tip - tail) / np.linalg.norm(tip - tail), -np.asarray(
            cube.face(PAPER_FACES[j]).normal), atol=1e-12)
    assert [m.text for m in by_ns['labels']] == [f'finger {j}: face {f}' for j, f in enumerate(PAPER_FACES)]
    # the next plan's markers replace them: a refused request leaves the object and no grasp, a missing
    # mesh nothing
    assert ros.plan(face_indices=[0, 1, 2, 9]).status == INVALID_REQUEST
    assert ros.spin_until(lambda: len(ros.markers) >= 2)
    refused = [(m.action, m.ns) for m in ros.markers[-1].markers]
    assert refused == [(Marker.DELETEALL, ''), (Marker.ADD, 'object')]
    assert ros.plan(mesh_path='/no/such/mesh.obj').status == INVALID_REQUEST
    assert ros.spin_until(lambda: len(ros.markers) >= 3)
    assert [m.action for m in ros.markers[-1].markers] == [Marker.DELETEALL]


def test_markers_show_the_scene_the_fingertips_and_their_approaches(ros, tmp_path):
    import trimesh
    from formclosure_interfaces.msg import CollisionObject
    from geometry_msgs.msg import Pose
    from rclpy.parameter import Parameter
    from shape_msgs.msg import Plane, SolidPrimitive
    path = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.12, 0.08, 0.05)).export(path)
    wall = CollisionObject(id='wall', pose=Pose(), primitives=[
        SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.01, 0.3, 0.3]),
        SolidPrimitive(type=SolidPrimitive.CONE, dimensions=[0.1, 0.02])])
    wall.pose.position.x = 0.09
    wall.pose.orientation.w = 1.0
    options = [Parameter(n, value=v).to_parameter_msg() for n, v in
               (('friction_coefficient', 0.5), ('fingertip_radius', 0.005), ('approach_distance', 0.03))]
    ros.markers.clear()
    response = ros.plan(mesh_path=str(path), options=options, collision_objects=[wall],
                        support_planes=[Plane(coef=[0.0, 0.0, 1.0, 0.025])])
    assert response.success, response.message
    assert ros.spin_until(lambda: len(ros.markers) >= 1)
    by_ns = {}
    for m in ros.markers[-1].markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
    box, cone, table = by_ns['scene']
    assert box.type == Marker.CUBE and (box.scale.x, box.scale.y, box.scale.z) == (0.01, 0.3, 0.3)
    assert box.pose.position.x == 0.09
    assert cone.type == Marker.TRIANGLE_LIST and abs(xyz(cone.points)[:, 2].max() - 0.05) < 1e-12  # tip up
    assert table.type == Marker.CUBE and table.pose.position.z < -0.025 < table.pose.position.z + 0.01
    for j, way in enumerate(by_ns['approaches']):   # from the fingertip's centre, 3 cm out along the normal
        start, end = xyz(way.points)
        np.testing.assert_allclose(start, xyz([by_ns['contacts'][j].pose.position])[0])
        assert abs(np.linalg.norm(end - start) - 0.03) < 1e-12
    diameters = {m.scale.x for m in by_ns['contacts']}
    assert diameters == {max(0.01, 0.04 * np.linalg.norm([0.06, 0.04, 0.025]))}
