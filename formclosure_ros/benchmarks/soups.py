"""Triangle soups as stacks send them, each built from a watertight original, and their benchmark:
``python -m formclosure_ros.benchmarks.soups [--quick] [--json FILE]``.

The builders (:func:`can`, :func:`box_of_overlapping_quads`, :func:`mug_with_internal_faces`,
:func:`flipped_can`, :func:`touching_decomposition`, :func:`hemispheres_and_sphere`) return
``(soup, original)``: the soup is what a file holds (several surfaces, some open, T-junctions, internal
faces, flipped triangles, pieces touching 1e-7 apart), the original the watertight solid it stands for,
which gives the truth (the centre of mass, and winding numbers for an independent check of each grasp).
The library's tests (``test/geometry/test_solid.py``) plan on them.

For each small soup, in metres and in millimetres loaded with ``scale=0.001``, the benchmark prints the
load time, ``report.solid``, ``center_of_mass_source``, the centre of mass's error against the original's
relative to the characteristic length, the plan (mu 0.5, 3 grasps: time, status) and how many claimed
grasps :func:`formclosure_ros.solver.verification.contact_problems` finds a problem with (against the
original).  Then the two targets of issue 19, each beside its target: loading a ~100k-triangle soup
(< 2 s; beside it, a 6k-triangle can of long slivers, as CAD exports cylinders), and the median plan
with automatic faces (4 fingers, mu 0.5, default options) on soups up to 10k triangles (<= 0.1 s).
Times are single runs or medians on whatever the machine is doing.  This is a benchmark, not a test: it
asserts nothing and prints ``met`` or ``not met``.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import time

import numpy as np
import trimesh

from formclosure_ros.benchmarks.measure import benchmark_main
from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.common.options import PlanOptions
from formclosure_ros.geometry.mesh import load_object, object_from_mesh
from formclosure_ros.planning.request import plan_grasp
from formclosure_ros.solver.verification import contact_problems

#: The plan of the per-soup table (as the library's tests plan on the soups).
OPTIONS = PlanOptions(friction_coefficient=0.5, max_grasps=3, ascent_patience=0)   # the search's grasps
#: The plan of the solve target: automatic faces, 4 fingers, mu 0.5, the search alone (issue 19's target
#: predates the epsilon ascent, which spends the time limit on a better grasp: see DEFAULT_OPTIONS).
TARGET_OPTIONS = PlanOptions(friction_coefficient=0.5, finger_count=4, ascent_patience=0)
#: The same with every other option at its default (the ascent on): its total time and its first grasp.
DEFAULT_OPTIONS = PlanOptions(friction_coefficient=0.5, finger_count=4)
#: Issue 19's targets: seconds to load a ~100k-triangle soup, median seconds of a plan up to 10k triangles.
LOAD_TARGET_S = 2.0
SOLVE_TARGET_S = 0.1
#: Largest centre-of-mass error, relative to the characteristic length, the issue accepts.
COM_TOLERANCE = 1e-3
#: Coordinates of the millimetre variants, loaded back with ``scale=MM``.
MM = 0.001


def can(r: float = 0.03, h: float = 0.1, sections: int = 48) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A tube and two caps, not welded: each cap's rim has the tube's vertices and the midpoints of its
    edges (T-junctions).  The original is the closed cylinder."""
    original = trimesh.creation.cylinder(radius=r, height=h, sections=sections)
    side = np.abs(original.face_normals[:, 2]) < 0.5
    tube = trimesh.Trimesh(original.vertices, original.faces[side], process=False)
    tube.remove_unreferenced_vertices()
    angles = np.linspace(0, 2 * np.pi, 2 * sections, endpoint=False)
    radius = np.where(np.arange(2 * sections) % 2 == 0, r, r * np.cos(np.pi / sections))  # on the chords
    caps = []
    for z, up in ((h / 2, True), (-h / 2, False)):
        ring = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(len(angles), z)]
        fan = np.array([[0, 1 + k, 1 + (k + 1) % len(angles)] for k in range(len(angles))])
        caps.append(trimesh.Trimesh(np.vstack([[0, 0, z], ring]), fan if up else fan[:, ::-1], process=False))
    return trimesh.util.concatenate([tube, *caps]), original


def box_of_overlapping_quads(extents=(0.1, 0.06, 0.04), overlap: float = 0.02
                             ) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """Six separate quads, each reaching ``overlap`` of the box's size past its edges (not welded).  The
    original is the box."""
    original = trimesh.creation.box(extents=extents)
    half, reach = np.array(extents) / 2, overlap * max(extents)
    quads = []
    for axis in range(3):
        u, v = [k for k in range(3) if k != axis]
        for sign in (1, -1):
            corners = np.zeros((4, 3))
            corners[:, axis] = sign * half[axis]
            corners[:, u] = np.array([-1, 1, 1, -1]) * (half[u] + reach)
            corners[:, v] = np.array([-1, -1, 1, 1]) * (half[v] + reach)
            faces = np.array([[0, 1, 2], [0, 2, 3]])
            quad = trimesh.Trimesh(corners, faces, process=False)
            if np.dot(quad.face_normals[0], np.eye(3)[axis] * sign) < 0:
                quad = trimesh.Trimesh(corners, faces[:, ::-1], process=False)
            quads.append(quad)
    return trimesh.util.concatenate(quads), original


def mug_with_internal_faces() -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """A closed box with an open wall inside it (a modelling leftover): the wall is no surface.  The
    original is the box."""
    original = trimesh.creation.box(extents=(0.08, 0.08, 0.1))
    wall = trimesh.Trimesh([[-0.03, -0.03, 0], [0.03, -0.03, 0], [0.03, 0.03, 0], [-0.03, 0.03, 0]],
                           [[0, 1, 2], [0, 2, 3]], process=False)
    return trimesh.util.concatenate([original, wall]), original


def flipped(soup: trimesh.Trimesh, fraction: float = 0.25, seed: int = 0) -> trimesh.Trimesh:
    """The soup with ``fraction`` of its triangles wound the other way (a soup, not a pair: it applies to
    any builder's soup; :func:`flipped_can` is the pair)."""
    faces = soup.faces.copy()
    k = np.random.default_rng(seed).choice(len(faces), int(fraction * len(faces)), replace=False)
    faces[k] = faces[k][:, ::-1]
    return trimesh.Trimesh(soup.vertices, faces, process=False)


def flipped_can(fraction: float = 0.25, seed: int = 0) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """:func:`can` with ``fraction`` of its triangles wound the other way; the original is the cylinder."""
    soup, original = can()
    return flipped(soup, fraction, seed), original


def touching_decomposition(gap: float = 1e-7) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """Two boxes that touch face to face ``gap`` (relative) apart, bridged by a third entering both: the
    union keeps the slit between the two as a seam.  The original is the union of one long box and the
    bridge (manifold3d)."""
    size = 0.1
    a = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    a.apply_translation((-0.025, 0, 0))
    b = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    b.apply_translation((0.025 + gap * size, 0, 0))
    bridge = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    bridge.apply_translation((0, 0, 0.025))
    original = trimesh.boolean.union([trimesh.creation.box(extents=(0.1, 0.05, 0.05)), bridge.copy()],
                                     engine="manifold")
    return trimesh.util.concatenate([a, b, bridge]), original


def hemispheres_and_sphere(subdivisions: int = 6, small_subdivisions: int = 5, radius: float = 0.05,
                           shift: float = 1e-6) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """An icosphere split into two open hemispheres (by their triangles' centroids), the upper one moved
    up ``shift`` of the diameter, and a closed sphere of 0.4 of the radius entering the top.  Subdivisions
    6 and 5: 81,920 + 20,480 = 102,400 triangles; 4 and 3: 6,400.  The original is the union of the
    unsplit sphere and the small one (manifold3d); the shift moves the truth by ~1e-6 of the size."""
    sphere = trimesh.creation.icosphere(subdivisions, radius=radius)
    up = sphere.triangles_center[:, 2] > 0
    halves = []
    for rows in (up, ~up):
        half = trimesh.Trimesh(sphere.vertices, sphere.faces[rows], process=False)
        half.remove_unreferenced_vertices()
        halves.append(half)
    halves[0].apply_translation((0, 0, shift * 2 * radius))
    small = trimesh.creation.icosphere(small_subdivisions, radius=0.4 * radius)
    small.apply_translation((0, 0, radius))
    original = trimesh.boolean.union([sphere, small.copy()], engine="manifold")
    return trimesh.util.concatenate([*halves, small]), original


#: The small soups of the per-soup table and the library's tests, by name.
SOUPS = {
    "can of a tube and two caps": can,
    "box of six overlapping quads": box_of_overlapping_quads,
    "mug with internal faces": mug_with_internal_faces,
    "can with a quarter of its triangles flipped": flipped_can,
    "decomposition touching at 1e-7": touching_decomposition,
}


def in_millimetres(soup: trimesh.Trimesh) -> trimesh.Trimesh:
    """The soup with its coordinates in millimetres (times 1000), its triangles as they are."""
    return trimesh.Trimesh(np.asarray(soup.vertices) / MM, soup.faces, process=False)


def _truth(original: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(original.vertices, dtype=float), np.asarray(original.faces)


def _com_error(obj, original: trimesh.Trimesh) -> float:
    """Distance of the object's centre of mass from the original's, over the characteristic length."""
    return float(np.linalg.norm(obj.center_of_mass - original.center_mass) / obj.characteristic_length)


def measure_soup(name: str, soup: trimesh.Trimesh, original: trimesh.Trimesh, scale: float = 1.0,
                 options: PlanOptions = OPTIONS) -> dict:
    """One row: load ``soup`` (coordinates times ``scale`` are the original's), plan on it, check every
    claimed grasp against the original.  A refused soup is a row with ``error`` set."""
    row = {"soup": name, "units": "m" if scale == 1.0 else f"mm, scale={scale:g}",
           "triangles": len(soup.faces)}
    t0 = time.perf_counter()
    try:
        obj = object_from_mesh(soup, name=name, scale=scale)
    except InvalidInputError as exc:
        return {**row, "load_s": time.perf_counter() - t0, "error": str(exc)}
    row.update(load_s=time.perf_counter() - t0, error=None, solid=obj.report.solid,
               center_of_mass_source=obj.center_of_mass_source, faces=len(obj.faces),
               characteristic_length=float(obj.characteristic_length),
               center_of_mass=[float(x) for x in obj.center_of_mass], com_error=_com_error(obj, original))
    t0 = time.perf_counter()
    result = plan_grasp(obj, options=options)
    row.update(plan_s=time.perf_counter() - t0, status=str(result.status), claimed=len(result.grasps))
    problems = []
    for grasp in result.grasps:
        found = contact_problems(obj, grasp.face_indices, grasp.contact_points, result.torque_scale,
                                 options, original=_truth(original))
        if found:
            problems.append({"faces": [int(i) for i in grasp.face_indices], "problems": found})
    row.update(false_claims=len(problems), problems=problems)
    return row


def measure_soups(soups: dict | None = None) -> list[dict]:
    """The per-soup table: each soup in metres, then in millimetres loaded with ``scale=0.001``."""
    rows = []
    for name, make in (SOUPS if soups is None else soups).items():
        soup, original = make()
        rows.append(measure_soup(name, soup, original))
        rows.append(measure_soup(name, in_millimetres(soup), original, scale=MM))
    return rows


def _median_s(fn, repeats: int) -> tuple[float, list[float]]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def load_target(repeats: int) -> list[dict]:
    """Target (a): loading ~100k-triangle soups, from arrays (``object_from_mesh``) and from a binary STL
    file (``load_object``: the file's parse included); the median of ``repeats`` loads each."""
    rows = []
    with tempfile.TemporaryDirectory() as directory:
        big, original = hemispheres_and_sphere()
        slivers, can_original = can(sections=1000)
        for name, soup, original in (("hemispheres 1e-6 apart + sphere", big, original),
                                     ("the same, a quarter of its triangles flipped", flipped(big), original),
                                     ("can of 1000 sections: 6k long slivers", slivers, can_original)):
            path = os.path.join(directory, "soup.stl")
            soup.export(path)
            for source, load in (("arrays", lambda: object_from_mesh(soup)),
                                 ("binary STL", lambda: load_object(path))):
                row = {"soup": name, "source": source, "triangles": len(soup.faces)}
                try:
                    seconds, times = _median_s(load, repeats)
                    obj = load()
                except InvalidInputError as exc:
                    rows.append({**row, "error": str(exc)})
                    continue
                rows.append({**row, "error": None, "load_s": seconds, "times_s": times,
                             "solid": obj.report.solid, "center_of_mass_source": obj.center_of_mass_source,
                             "com_error": _com_error(obj, original), "summary": obj.report.summary()})
    return rows


def solve_meshes() -> dict:
    """The soups of the solve target, all up to 10k triangles: the small soups, a can of 400 sections
    (2,400 triangles) and the hemispheres with a sphere at subdivisions 4 and 3 (6,400)."""
    meshes = {name: make for name, make in SOUPS.items()}
    meshes["can of a tube and two caps, 400 sections"] = lambda: can(sections=400)
    meshes["hemispheres 1e-6 apart + sphere, 6.4k"] = lambda: hemispheres_and_sphere(4, 3)
    return meshes


def solve_target(repeats: int) -> dict:
    """Target (b): plan time with automatic faces (4 fingers, mu 0.5, the search alone:
    :data:`TARGET_OPTIONS`) on each soup of :func:`solve_meshes`.  ``cold``: the first plan on a freshly
    built object (each repeat builds one, not timed); ``warm``: further plans on the same object (its
    planners cached).  The figure is the median over the soups of each soup's median cold plan.  Beside
    it, one plan with :data:`DEFAULT_OPTIONS` on a fresh object: ``default_s``, its whole time (the ascent
    runs to its patience or the time limit), and ``first_s``, when its first form-closure grasp was
    found (what the action's feedback gets then)."""
    rows = []
    for name, make in solve_meshes().items():
        soup, original = make()
        cold, status = [], ""
        for _ in range(repeats):
            obj = object_from_mesh(soup)
            t0 = time.perf_counter()
            result = plan_grasp(obj, options=TARGET_OPTIONS)
            cold.append(time.perf_counter() - t0)
            status = str(result.status)
        problems = sum(bool(contact_problems(obj, g.face_indices, g.contact_points, result.torque_scale,
                                             TARGET_OPTIONS, original=_truth(original)))
                       for g in result.grasps)
        warm, _ = _median_s(lambda: plan_grasp(obj, options=TARGET_OPTIONS), repeats)
        fresh, found = object_from_mesh(soup), []
        t0 = time.perf_counter()
        plan_grasp(fresh, options=DEFAULT_OPTIONS, on_grasp=lambda _: found.append(time.perf_counter()))
        default = time.perf_counter() - t0
        rows.append({"soup": name, "triangles": len(soup.faces), "cold_s": statistics.median(cold),
                     "warm_s": warm, "status": status, "false_claims": problems, "default_s": default,
                     "first_s": found[0] - t0 if found else math.nan})
    return {"rows": rows, "median_cold_s": statistics.median(r["cold_s"] for r in rows),
            "median_warm_s": statistics.median(r["warm_s"] for r in rows),
            "median_default_s": statistics.median(r["default_s"] for r in rows),
            "median_first_s": statistics.median(r["first_s"] for r in rows)}


def run(quick: bool = False, targets: bool = True) -> dict:
    """The per-soup table and, with ``targets``, the two targets (``quick``: one load, 3 plans each)."""
    results = {"soups": measure_soups()}
    if targets:
        results["load_target"] = {"target_s": LOAD_TARGET_S, "rows": load_target(1 if quick else 3)}
        results["solve_target"] = {"target_s": SOLVE_TARGET_S, **solve_target(3 if quick else 11)}
    return results


def _met(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def text_report(results: dict) -> str:
    """The tables, as printed."""
    lines = ["Triangle soups (mu 0.5, 3 grasps), every claim checked against the watertight original",
             f"{'soup':45s}{'units':>16s}{'tri':>5s}{'load':>8s}  {'solid':7s}{'centre of mass':22s}"
             f"{'com err':>9s}{'plan':>8s}  {'status':13s}{'claims':>7s}{'false':>6s}"]
    for r in results["soups"]:
        head = f"{r['soup']:45s}{r['units']:>16s}{r['triangles']:>5d}{r['load_s']:>7.3f}s  "
        if r["error"]:
            lines.append(head + f"REFUSED: {r['error'][:100]}")
            continue
        lines.append(head + f"{r['solid']:8s}{r['center_of_mass_source']:22s}{r['com_error']:>9.1e}"
                     f"{r['plan_s']:>7.3f}s  {r['status']:13s}{r['claimed']:>7d}{r['false_claims']:>6d}")
    for r in results["soups"]:
        for p in r.get("problems") or ():
            lines.append(f"  FALSE CLAIM {r['soup']} ({r['units']}) faces {p['faces']}: {p['problems']}")
    if "load_target" in results:
        t = results["load_target"]
        lines.append(f"\nTarget (a): loading a ~100k-triangle soup, target < {t['target_s']:g} s")
        for r in t["rows"]:
            head = f"  {r['soup']:46s}{r['source']:>11s}{r['triangles']:>8d} tri"
            if r["error"]:
                lines.append(head + f"  REFUSED: {r['error'][:100]}")
                continue
            verdict = _met(r["load_s"] < t["target_s"]) if r["triangles"] >= 50_000 else "(not 100k)"
            lines.append(head + f"{r['load_s']:>7.2f} s  {verdict:11s}"
                         f"{r['solid']:8s}{r['center_of_mass_source']:20s} com err {r['com_error']:.1e}")
    if "solve_target" in results:
        t = results["solve_target"]
        lines.append(f"\nTarget (b): plan, automatic faces, 4 fingers, mu 0.5, the search alone "
                     f"(ascent_patience 0), target median <= {t['target_s']:g} s; beside it the default "
                     "options (the ascent on): the whole plan and its first grasp")
        for r in t["rows"]:
            lines.append(f"  {r['soup']:46s}{r['triangles']:>6d} tri  cold {1e3 * r['cold_s']:7.1f} ms  "
                         f"warm {1e3 * r['warm_s']:7.1f} ms  {r['status']:13s} "
                         f"false claims {r['false_claims']}  default {r['default_s']:6.2f} s, first grasp "
                         f"{1e3 * r['first_s']:6.1f} ms")
        lines.append(f"  median over the soups: cold {1e3 * t['median_cold_s']:.1f} ms "
                     f"({_met(t['median_cold_s'] <= t['target_s'])}), warm {1e3 * t['median_warm_s']:.1f} ms "
                     f"({_met(t['median_warm_s'] <= t['target_s'])}); default options "
                     f"{t['median_default_s']:.2f} s, first grasp {1e3 * t['median_first_s']:.1f} ms")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run the benchmark; print the tables and, with ``--json``, write them."""
    return benchmark_main("formclosure_ros.benchmarks.soups", __doc__,
                          "one load of each 100k soup, 3 plans a soup", run, text_report, argv)


if __name__ == "__main__":
    sys.exit(main())
