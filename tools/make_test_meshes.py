"""Write the convex decompositions the tests use (test/meshes/), with CoACD: run it again to remake them.

    .venv/bin/pip install coacd==1.0.14 && .venv/bin/python tools/make_test_meshes.py

CoACD is not a dependency of the package or of the tests: the files are committed, and the tests read them
as a manipulation stack would receive them (one OBJ with a vertex list per piece, and the same pieces as
one binary STL, a triangle soup).
"""
import pathlib

import coacd
import trimesh

OUT = pathlib.Path(__file__).resolve().parents[1] / 'test' / 'meshes'
OBJECTS = {
    # a torus of 10 cm, in metres: the pieces of a ring meet along cut planes
    'torus_coacd': trimesh.creation.torus(0.1, 0.03, major_sections=24, minor_sections=12),
    # an L bracket in millimetres, made of two overlapping bars (itself a two-piece file)
    'bracket_coacd': trimesh.boolean.union([trimesh.creation.box((400.0, 100.0, 100.0)),
                                            trimesh.creation.box((100.0, 400.0, 100.0))], engine='manifold'),
}


def main() -> None:
    coacd.set_log_level('error')
    OUT.mkdir(exist_ok=True)
    for name, mesh in OBJECTS.items():
        parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.05,
                                max_convex_hull=16, seed=1)
        pieces = [trimesh.Trimesh(v, f) for v, f in parts]
        soup = trimesh.util.concatenate(pieces)
        soup.export(OUT / f'{name}.obj')
        soup.export(OUT / f'{name}.stl')
        print(f'{name}: {len(pieces)} pieces, {len(soup.faces)} triangles')


if __name__ == '__main__':
    main()
