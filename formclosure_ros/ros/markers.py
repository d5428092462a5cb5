"""RViz markers of a plan (``~/markers``): the object, the contacts, the friction cones, the normals, labels.

One ``visualization_msgs/MarkerArray`` per plan, in the frame of the answer: first a ``DELETEALL`` (so
the markers of the previous plan go), then

* ``object`` (id 0): the object's triangles, a ``TRIANGLE_LIST`` whose pose is the object's pose (its
  points are in the mesh frame, built once per object); above :data:`MARKER_TRIANGLES` triangles a
  ``MESH_RESOURCE`` of the mesh file instead (none for a large inline mesh);
* per finger ``j`` (id ``j``, one colour per finger): ``contacts`` (a sphere at the contact, or, for a
  fingertip with a radius, the fingertip itself on its centre), ``friction_cones`` (a ``LINE_LIST`` of
  the linearized cone's edges, outside the surface, apex at the contact), ``normals`` (an arrow along
  the inward normal, ending at the contact), ``labels`` (``finger j: face f``) and, with an
  ``approach_distance``, ``approaches`` (a line from the fingertip's centre out along the normal, as far
  as it comes from);
* with a scene, ``scene`` (ids from 0): each obstacle's primitives (``CUBE``, ``SPHERE``, ``CYLINDER``,
  a cone as a ``TRIANGLE_LIST``), meshes (``TRIANGLE_LIST``) and planes, and each support plane, as a
  thin square slab under the plane, 3 characteristic lengths wide, centred under the object;
* with a hand, ``hand`` (ids from 0): its links at the grasp's posture (the URDF's visual geometry,
  else its collision geometry: ``CUBE``, ``SPHERE``, ``CYLINDER``, ``MESH_RESOURCE``).

Lengths are fractions of the object's characteristic length, so that any object's markers read the same.
"""

from __future__ import annotations

import os
import weakref

import numpy as np
from geometry_msgs.msg import Point, Pose, Vector3
from scipy.spatial.transform import Rotation
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.hand.model import HandModel
from formclosure_ros.ros.convert import point_msg, quaternion_msg
from formclosure_ros.ros.placement import Placement
from formclosure_ros.scene.model import Scene, pose_matrix
from formclosure_ros.solver.wrenches import friction_cone_edges

#: Most triangles drawn as a TRIANGLE_LIST (60,000 points, kept per object and built once): it bounds the
#: message and its build; a larger mesh file is drawn as a MESH_RESOURCE.
MARKER_TRIANGLES = 20_000
#: Length of the cone edges and normal arrows, as a fraction of the characteristic length.
ARROW_LENGTH = 0.15
#: One colour per finger (matplotlib's tab10), RGB.
PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
NAMESPACES = ('object', 'contacts', 'friction_cones', 'normals', 'labels', 'approaches', 'scene', 'hand')

_OBJECT_POINTS: 'weakref.WeakKeyDictionary[GraspObject, list]' = weakref.WeakKeyDictionary()


def delete_all(frame_id: str, stamp) -> Marker:
    marker = Marker(action=Marker.DELETEALL)
    marker.header.frame_id, marker.header.stamp = frame_id, stamp
    return marker


def plan_markers(obj: GraspObject | None, result: PlanResult, placement: Placement, stamp,
                 friction_coefficient: float, cone_edges: int, fingertip_radius: float = 0.0,
                 approach_distance: float = 0.0, scene: Scene | None = None,
                 hand: HandModel | None = None) -> MarkerArray:
    """The markers of a plan's grasp (its best grasp when not form closure; only DELETEALL when it has
    none or there is no object); with the ``hand`` of a hand grasp, the hand at its posture."""
    frame = placement.frame_id
    markers = [delete_all(frame, stamp)]
    if obj is None:
        return MarkerArray(markers=markers)

    def marker(ns: str, id_: int, type_: int, rgb, alpha: float = 1.0) -> Marker:
        m = Marker(ns=ns, id=id_, type=type_, action=Marker.ADD, frame_locked=False)
        m.header.frame_id, m.header.stamp = frame, stamp
        m.pose.orientation.w = 1.0
        m.color = ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=alpha)
        return m

    length = ARROW_LENGTH * obj.characteristic_length
    shape = _object_marker(obj, placement, marker)
    if shape is not None:
        markers.append(shape)
    points = np.asarray(result.contact_points)
    for j, (face_index, contact) in enumerate(zip(result.face_indices, points)):
        rgb = PALETTE[j % len(PALETTE)]
        face = obj.face(face_index)
        n_in = -np.asarray(face.normal, dtype=float)
        edges = friction_cone_edges(face, friction_coefficient, cone_edges)  # eq. (1)
        edges /= np.linalg.norm(edges, axis=1, keepdims=True)
        centre = contact - fingertip_radius * n_in  # the fingertip's centre (the contact for radius 0)
        placed = placement.points(np.vstack([contact, contact - length * edges, contact - length * n_in,
                                             contact - 1.25 * length * n_in, centre]))
        at, cone_ends, arrow_tail, label_at = placed[0], placed[1:1 + cone_edges], placed[-3], placed[-2]

        sphere = marker('contacts', j, Marker.SPHERE, rgb)
        sphere.pose = Pose(position=point_msg(placed[-1]))
        sphere.pose.orientation.w = 1.0
        diameter = max(2.0 * fingertip_radius, 0.04 * obj.characteristic_length)
        sphere.scale = Vector3(x=diameter, y=diameter, z=diameter)
        cone = marker('friction_cones', j, Marker.LINE_LIST, rgb, 0.8)
        cone.scale.x = 0.005 * obj.characteristic_length
        cone.points = [point_msg(p) for end in cone_ends for p in (at, end)]
        arrow = marker('normals', j, Marker.ARROW, rgb)
        arrow.points = [point_msg(arrow_tail), point_msg(at)]  # pointing the way the fingertip pushes
        arrow.scale = Vector3(x=0.01 * obj.characteristic_length, y=0.025 * obj.characteristic_length,
                              z=0.04 * obj.characteristic_length)
        label = marker('labels', j, Marker.TEXT_VIEW_FACING, (1.0, 1.0, 1.0))
        label.pose = Pose(position=point_msg(label_at))
        label.pose.orientation.w = 1.0
        label.scale.z = 0.06 * obj.characteristic_length
        label.text = f'finger {j}: face {face_index}'
        markers += [sphere, cone, arrow, label]
        if approach_distance > 0:
            way = marker('approaches', j, Marker.LINE_LIST, rgb, 0.8)
            way.scale.x = 0.005 * obj.characteristic_length
            ends = placement.points(np.vstack([centre, centre - approach_distance * n_in]))
            way.points = [point_msg(p) for p in ends]
            markers.append(way)
    if scene is not None:
        markers += _scene_markers(scene, obj, placement, marker)
    if hand is not None and result.hand is not None:
        markers += _hand_markers(hand, result.hand, placement, marker)
    return MarkerArray(markers=markers)


#: Colour of the hand.
HAND_RGB = (0.75, 0.75, 0.8)


def _hand_markers(hand: HandModel, posture, placement: Placement, marker) -> list[Marker]:
    """The hand's links at the grasp's posture (``hand``, ids from 0), in the answer's frame."""
    frame = pose_matrix(placement.translation, placement.quaternion)
    q = np.concatenate([posture.position, posture.orientation, posture.positions])
    out = []
    for shape in hand.link_shapes(q):
        d = shape.dimensions
        if shape.kind == 'mesh':
            m = marker('hand', len(out), Marker.MESH_RESOURCE, HAND_RGB, 0.8)
            m.mesh_resource = 'file://' + shape.mesh_path
            scale = d
        else:
            m = marker('hand', len(out), _PRIMITIVE_MARKERS[shape.kind], HAND_RGB, 0.8)
            scale = {'box': d, 'sphere': (2 * d[0],) * 3, 'cylinder': (2 * d[1], 2 * d[1], d[0])}[shape.kind]
        placed = frame @ shape.pose
        m.pose = Pose(position=point_msg(placed[:3, 3]),
                      orientation=quaternion_msg(Rotation.from_matrix(placed[:3, :3]).as_quat()))
        m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
        out.append(m)
    return out


#: Colour of the scene's obstacles and supports.
SCENE_RGB = (0.55, 0.45, 0.35)
#: Marker type of each primitive drawn as itself (a cone is drawn as triangles).
_PRIMITIVE_MARKERS = {'box': Marker.CUBE, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER}


def _scene_markers(scene: Scene, obj: GraspObject, placement: Placement, marker) -> list[Marker]:
    """The scene's shapes, in the answer's frame (see the module docstring)."""
    frame = pose_matrix(placement.translation, placement.quaternion)
    out = []

    def shape(type_: int, pose: np.ndarray, scale) -> Marker:
        m = marker('scene', len(out), type_, SCENE_RGB, 0.5)
        placed = frame @ pose
        m.pose = Pose(position=point_msg(placed[:3, 3]),
                      orientation=quaternion_msg(Rotation.from_matrix(placed[:3, :3]).as_quat()))
        m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
        out.append(m)
        return m

    def triangles(pose: np.ndarray, corners: np.ndarray) -> None:
        m = shape(Marker.TRIANGLE_LIST, pose, (1.0, 1.0, 1.0))
        m.points = [point_msg(p) for p in corners.reshape(-1, 3)]

    for obstacle in scene.objects:
        for p in obstacle.primitives:
            d = p.dimensions
            if p.kind == 'cone':
                triangles(np.eye(4), p.mesh().triangles)
            else:
                scale = {'box': d, 'sphere': (2 * d[0],) * 3}.get(p.kind, (2 * d[-1], 2 * d[-1], d[0]))
                shape(_PRIMITIVE_MARKERS[p.kind], p.pose, scale)
        for mesh in obstacle.meshes:
            triangles(np.eye(4), mesh.vertices[mesh.triangles])
    width = 3 * obj.characteristic_length
    for plane in (*scene.supports, *(p for o in scene.objects for p in o.planes)):
        # a slab under the plane, centred under the object's centre of mass
        thickness = 0.01 * obj.characteristic_length
        pose = plane.frame_under(obj.center_of_mass)
        pose[:3, 3] -= 0.5 * thickness * plane.normal
        shape(Marker.CUBE, pose, (width, width, thickness))
    return out


def _object_marker(obj: GraspObject, placement: Placement, marker) -> Marker | None:
    triangles = len(obj.mesh.faces)
    if triangles > MARKER_TRIANGLES and not (obj.path and os.path.isfile(obj.path)):
        return None
    shape = marker('object', 0, Marker.TRIANGLE_LIST, (0.7, 0.7, 0.75), 0.6)
    shape.pose = Pose(position=point_msg(placement.translation),
                      orientation=quaternion_msg(placement.quaternion))
    shape.scale = Vector3(x=1.0, y=1.0, z=1.0)
    if triangles > MARKER_TRIANGLES:
        shape.type = Marker.MESH_RESOURCE
        shape.mesh_resource = 'file://' + obj.path
        return shape
    if obj not in _OBJECT_POINTS:
        corners = np.asarray(obj.mesh.vertices)[np.asarray(obj.mesh.faces).ravel()]
        _OBJECT_POINTS[obj] = [Point(x=x, y=y, z=z) for x, y, z in corners.tolist()]
    shape.points = _OBJECT_POINTS[obj]
    return shape
