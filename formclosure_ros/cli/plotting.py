"""Figures of a plan: ``|PO| - |PQ|`` per iteration and a 3D view of the grasp, or the grasp alone.

Matplotlib is imported inside the functions and drawn on a bare
:class:`matplotlib.figure.Figure` with the Agg canvas, so importing this
module is cheap and no GUI backend or global pyplot state is involved.
"""

from __future__ import annotations

import os

import numpy as np

from formclosure_ros.common.result import PlanResult
from formclosure_ros.geometry.mesh import GraspObject
from formclosure_ros.solver.planner import PlanOptions
from formclosure_ros.solver.wrenches import friction_cone_edges

#: Length of the drawn friction-cone edges, relative to the object's characteristic length.
CONE_LENGTH = 0.25


def plot_plan(obj: GraspObject, result: PlanResult, options: PlanOptions, path: str | os.PathLike,
              scene=None, hand=None):
    """Write a two-panel figure of a plan to ``path`` (PNG); returns the figure.

    Left: ``|PO| - |PQ|`` against the iteration, one line per start of each face set, with the zero
    line and the form-closure point marked (the paper's Figs. 5, 7 and 8).  Right: the grasp
    (:func:`draw_grasp`).

    Parameters
    ----------
    obj
        The object planned on.
    result
        The plan's result.
    options
        The options of the plan (friction coefficient and cone edges; the fingertip's radius and
        approach).
    path
        Output file.
    scene
        The plan's :class:`~formclosure_ros.scene.model.Scene`, or None.
    hand
        The plan's :class:`~formclosure_ros.hand.model.HandModel`, or None.
    """
    from matplotlib.ticker import MaxNLocator

    fig = _figure((12, 5.5))
    ax = fig.add_subplot(1, 2, 1)
    _plot_history(ax, result)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    draw_grasp(fig.add_subplot(1, 2, 2, projection="3d"), obj, result, options, scene, hand)
    name = os.path.basename(obj.path) if obj.path else "mesh"
    fig.suptitle(f"{name}: {result.status.value}, {result.iterations} iteration(s), "
                 f"epsilon = {result.epsilon:.3g}")
    fig.tight_layout()
    fig.savefig(path, format="png")
    return fig


def plot_grasp(obj: GraspObject, result: PlanResult, options: PlanOptions, path: str | os.PathLike,
               title: str = "", scene=None, view: tuple[float, float] = (22.0, -60.0), hand=None):
    """Write a figure of the grasp alone (:func:`draw_grasp`, seen from ``view``: elevation and azimuth
    in degrees) to ``path`` (PNG); returns the figure."""
    fig = _figure((7.5, 6.5))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    draw_grasp(ax, obj, result, options, scene, hand)
    ax.view_init(*view)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, format="png")
    return fig


def _figure(size):
    """A bare Agg figure: no GUI backend, no pyplot state (matplotlib imported here only)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def draw_grasp(ax3, obj: GraspObject, result: PlanResult, options: PlanOptions, scene=None,
               hand=None) -> None:
    """The mesh, the chosen faces, the contact points, their linearized friction cones, the fingertips
    (spheres of ``fingertip_radius``) and their approaches, on a 3D axes with equal scales; with the
    ``hand`` (a :class:`~formclosure_ros.hand.model.HandModel`) of a hand grasp, its links at the grasp's
    posture.

    Each cone edge ``s_jl`` (the force the finger can apply, pointing into the object) is drawn as a
    segment of length ``CONE_LENGTH * characteristic_length`` that *ends* at the contact point, so the
    cone opens outside the object, where the finger is.  A scene's primitives and meshes are drawn as
    meshes, its planes as squares 3 characteristic lengths wide under the object.
    """
    mesh = obj.mesh
    x, y, z = np.asarray(mesh.vertices, dtype=float).T
    # plot_trisurf draws a Poly3DCollection (and spares an import of mpl_toolkits).
    ax3.plot_trisurf(x, y, z, triangles=mesh.faces, color="tab:gray", alpha=0.12, edgecolor="0.55",
                     linewidth=0.3)
    chosen = [obj.faces[i] for i in result.face_indices]
    for face in chosen:
        ax3.plot_trisurf(x, y, z, triangles=mesh.faces[face.triangles], color="tab:blue", alpha=0.15,
                         edgecolor="none")
        ax3.plot(*np.vstack([face.vertices, face.vertices[:1]]).T, color="tab:blue", linewidth=0.8)
    extent = [mesh.vertices]
    points = np.asarray(result.contact_points, dtype=float).reshape(-1, 3)
    length = CONE_LENGTH * obj.characteristic_length
    for j, (face, p) in enumerate(zip(chosen, points)):
        edges = friction_cone_edges(face, options.friction_coefficient, options.cone_edges)
        tails = p - length * edges / np.linalg.norm(edges, axis=1, keepdims=True)
        for i, t in enumerate(tails):
            ax3.plot(*np.stack([t, p]).T, color="tab:orange", linewidth=1.0,
                     label="friction cone edges (force on the object, ending at the contact)"
                     if i == j == 0 else None)
        ax3.plot(*np.vstack([tails, tails[:1]]).T, color="tab:orange", linewidth=0.6)
        ax3.text(*(tails.mean(axis=0)), f" {j}", color="tab:red", fontsize=9)
        extent.append(tails)
    if options.fingertip_radius > 0:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
        ball = options.fingertip_radius * np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
        for j, pose in enumerate(result.fingertip_poses):
            c = np.asarray(pose.position, dtype=float)
            ax3.plot_wireframe(*(ball + c[:, None, None]), color="tab:purple", linewidth=0.5,
                               label="fingertips" if j == 0 else None)
            extent.append(c + options.fingertip_radius * np.eye(3))
            extent.append(c - options.fingertip_radius * np.eye(3))
    if options.approach_distance > 0:
        for j, (face, p) in enumerate(zip(chosen, points)):
            centre = p + options.fingertip_radius * np.asarray(face.normal)
            way = np.stack([centre, centre + options.approach_distance * np.asarray(face.normal)])
            ax3.plot(*way.T, color="tab:green", linewidth=1.5, label="approaches" if j == 0 else None)
            extent.append(way)
    if scene is not None:
        for shape in _scene_meshes(scene, obj):
            sx, sy, sz = np.asarray(shape.vertices, dtype=float).T
            ax3.plot_trisurf(sx, sy, sz, triangles=shape.faces, color="tab:brown", alpha=0.25,
                             edgecolor="none")
    if hand is not None and result.hand is not None:
        for k, shape in enumerate(_hand_meshes(hand, result.hand)):
            hx, hy, hz = np.asarray(shape.vertices, dtype=float).T
            ax3.plot_trisurf(hx, hy, hz, triangles=shape.faces, color="tab:cyan", alpha=0.35,
                             edgecolor="none", label="the hand" if k == 0 else None)
            extent.append(shape.vertices)
    if len(points):
        ax3.scatter(*points.T, color="tab:red", s=25, depthshade=False, label="contact points")
        ax3.legend(loc="upper left", fontsize=8)
    _equal_axes(ax3, np.vstack(extent))
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel("z")
    ax3.set_title(f"faces {' '.join(map(str, result.face_indices))}, mu = {options.friction_coefficient:g}, "
                  f"m = {options.cone_edges}" + ("" if len(points) else "\n(no contact points)"))


#: Lines of the history panel that get a legend entry (more: the legend is left out).
LEGEND_LINES = 8


def _plot_history(ax, result: PlanResult) -> None:
    """``|PO| - |PQ|`` against the iteration, one line per start of each face set (automatic faces plan
    several sets, each from its own start 0)."""
    starts = list(dict.fromkeys((r.face_indices, r.start) for r in result.history))
    sets = len({faces for faces, _ in starts})
    for faces, s in starts:
        records = [r for r in result.history if (r.face_indices, r.start) == (faces, s)]
        label = "|PO| - |PQ|" if len(starts) == 1 else \
            (f"faces {' '.join(map(str, faces))}, " if sets > 1 else "") + f"start {s}"
        ax.plot([r.k for r in records], [r.distance_difference for r in records], marker="o", markersize=3,
                label=label)
    closure = [r for r in result.history if r.form_closure]
    if closure:
        ax.plot([r.k for r in closure[:1]], [r.distance_difference for r in closure[:1]], linestyle="none",
                marker="*", markersize=14, color="tab:green", label="form closure")
    if not starts:
        ax.text(0.5, 0.5, f"no grasp tested ({result.status.value})", transform=ax.transAxes,
                ha="center", va="center")
    ax.axhline(0.0, color="black", linewidth=0.8, linestyle="--")
    ax.set_xlabel("iteration k")
    ax.set_ylabel("|PO| - |PQ|")
    ax.set_title("distance difference (negative: form closure)")
    ax.grid(True, alpha=0.3)
    if starts and len(starts) <= LEGEND_LINES:
        ax.legend(fontsize=8)


def _equal_axes(ax, points: np.ndarray) -> None:
    """Same scale on the three axes: a cube around the points."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = (lo + hi) / 2.0, 1.05 * max((hi - lo).max() / 2.0, 1e-12)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def _hand_meshes(hand, posture) -> list:
    """The hand's link shapes at a grasp's posture, as trimesh meshes."""
    import trimesh
    q = np.concatenate([posture.position, posture.orientation, posture.positions])
    out = []
    for shape in hand.link_shapes(q):
        d = shape.dimensions
        if shape.kind == "box":
            mesh = trimesh.creation.box(extents=d)
        elif shape.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=d[1], height=d[0], sections=16)
        elif shape.kind == "sphere":
            mesh = trimesh.creation.icosphere(1, radius=d[0])
        else:
            mesh = trimesh.load(shape.mesh_path, force="mesh")
            mesh.apply_scale(d)
        mesh.apply_transform(shape.pose)
        out.append(mesh)
    return out


def _scene_meshes(scene, obj: GraspObject) -> list:
    """The scene's shapes as trimesh meshes (planes: squares under the object)."""
    import trimesh
    out = []
    for obstacle in scene.objects:
        out += [p.mesh() for p in obstacle.primitives]
        out += [trimesh.Trimesh(m.vertices, m.triangles, process=False) for m in obstacle.meshes]
    half = 1.5 * obj.characteristic_length
    square = np.array([[-half, -half, 0, 1], [half, -half, 0, 1], [half, half, 0, 1], [-half, half, 0, 1]])
    for plane in (*scene.supports, *(p for o in scene.objects for p in o.planes)):
        corners = (square @ plane.frame_under(obj.center_of_mass).T)[:, :3]
        out.append(trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]], process=False))
    return out
