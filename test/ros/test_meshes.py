"""Mesh URIs and the mesh cache (``ros/meshes.py``): reuse, memory bound, allowed directories, replaced
files, meshes of many pieces.
"""

import os
import shutil

import pytest

from formclosure_ros.common.exceptions import InvalidInputError
from formclosure_ros.geometry.mesh import load_object
from formclosure_ros.ros.meshes import MeshCache, object_bytes, resolve_mesh_uri

from node_testing import INVALID_REQUEST, NOT_FOUND


def test_a_mesh_used_again_is_not_loaded_again(ros, tmp_path, cube_path):
    mesh = tmp_path / 'cube.obj'
    shutil.copy(cube_path, mesh)
    cache = ros.node.meshes
    loads = cache.loads
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.plan(mesh_path=str(mesh)).success
    assert ros.list_faces(str(mesh)).success
    assert cache.loads == loads + 1 and cache.hits >= 2
    st = mesh.stat()
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # "touched": a new mtime
    assert ros.plan(mesh_path=str(mesh)).success
    assert cache.loads == loads + 2
    assert sum(1 for key in cache._entries if key[0][0] == os.path.realpath(mesh)) == 1  # old version dropped


def test_the_mesh_cache_is_bounded_by_memory(tmp_path):
    import trimesh
    paths = []
    for i in range(4):
        paths.append(str(tmp_path / f'm{i}.stl'))
        trimesh.creation.icosphere(3).export(paths[-1])            # 1280 triangles each
    one = object_bytes(load_object(paths[0]))
    cache = MeshCache(capacity_bytes=int(2.5 * one))
    for p in paths[:2]:
        cache.get(p)
    cache.get(paths[0])          # most recently used now
    cache.get(paths[2])          # evicts paths[1]: three would not fit
    assert len(cache) == 2 and cache.loads == 3 and cache.bytes <= cache.capacity_bytes
    cache.get(paths[0])
    assert cache.hits == 2
    cache.get(paths[1])          # loaded again
    assert cache.loads == 4
    tiny = MeshCache(capacity_bytes=one // 2)
    tiny.get(paths[3])
    assert len(tiny) == 0 and tiny.bytes == 0  # larger than the whole cache: not kept
    with pytest.raises(InvalidInputError, match='not found'):
        MeshCache().get(str(tmp_path / 'nothing.obj'))


@pytest.mark.parametrize('make', [
    lambda trimesh: trimesh.creation.uv_sphere(radius=0.1, count=[64, 64]),          # curved: a face each
    lambda trimesh: trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.03, sections=500),
    lambda trimesh: trimesh.creation.box((1, 2, 3)).subdivide().subdivide().subdivide().subdivide(),
], ids=['sphere', 'annulus', 'fine box'])
def test_the_cache_estimate_is_the_memory_an_object_holds(tmp_path, make):
    """The cache's figure of an object is within 25 % of what tracemalloc finds it holds (shapes and
    sizes other than those the constants were measured on)."""
    import gc
    import tracemalloc

    import trimesh
    path = tmp_path / 'object.stl'
    make(trimesh).export(path)
    gc.collect()
    tracemalloc.start()
    try:
        obj = load_object(path)
        gc.collect()
        held, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 0.75 * held < object_bytes(obj) < 1.25 * held, (held, object_bytes(obj))


def test_meshes_come_only_from_the_allowed_directories(ros, tmp_path, cube_path):
    inside = tmp_path / 'allowed'
    inside.mkdir()
    shutil.copy(cube_path, inside / 'cube.obj')
    (tmp_path / 'elsewhere.obj').symlink_to(inside / 'cube.obj')  # a link into it is its real path
    assert ros.set_parameter('mesh_directories', str(inside)).successful
    assert ros.plan(mesh_path=str(inside / 'cube.obj')).success
    assert ros.plan(mesh_path=str(tmp_path / 'elsewhere.obj')).success
    refused = ros.plan(mesh_path=str(cube_path))
    assert refused.status == INVALID_REQUEST and 'mesh_directories' in refused.message
    assert not ros.list_faces(str(cube_path)).success
    assert ros.set_parameter('mesh_directories', '').successful
    assert ros.plan(mesh_path=str(cube_path)).success


def test_a_replaced_file_with_its_old_mtime_is_loaded_again(ros, tmp_path, cube_path):
    """cp -p / rsync -t keep the mtime and the size; the key has the inode and the ctime too."""
    import trimesh
    mesh = tmp_path / 'part.stl'
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(mesh)
    first = ros.list_faces(str(mesh))
    st = mesh.stat()
    other = tmp_path / 'other.stl'
    trimesh.creation.box(extents=(3.0, 1.0, 1.0)).export(other)   # same size, other geometry
    assert other.stat().st_size == st.st_size
    os.replace(other, mesh)
    os.utime(mesh, ns=(st.st_atime_ns, st.st_mtime_ns))
    second = ros.list_faces(str(mesh))
    assert sorted(first.areas) != sorted(second.areas)  # not the stale object


def test_mesh_uris_resolve():
    share = resolve_mesh_uri('package://formclosure_ros/meshes/example1_cube.obj')
    assert os.path.isfile(share)
    assert resolve_mesh_uri('file:///tmp/a%20b.obj') == '/tmp/a b.obj'
    assert resolve_mesh_uri('file://localhost/tmp/x.obj') == '/tmp/x.obj'
    assert resolve_mesh_uri('meshes/x.obj') == 'meshes/x.obj'
    for bad in ('', '  ', 'package://formclosure_ros', 'package://no_such_package_here/x.obj',
                'ftp://host/x.obj', 'file://otherhost/x.obj'):
        with pytest.raises(InvalidInputError):
            resolve_mesh_uri(bad)


def test_a_mesh_of_many_pieces_is_refused_or_stopped_and_never_cached(ros, tmp_path):
    """More than max_pieces: INVALID_REQUEST naming the limit; a clean-up of pieces past the time limit:
    NOT_FOUND, time_limit, and not cached (the next request loads the mesh again)."""
    import trimesh
    apart = tmp_path / 'apart.stl'
    trimesh.util.concatenate([trimesh.creation.box(bounds=[[3 * k, 0, 0], [3 * k + 1, 1, 1]])
                              for k in range(3)]).export(apart)
    assert ros.set_parameter('max_pieces', 2).successful
    refused = ros.plan(mesh_path=str(apart))
    assert refused.status == INVALID_REQUEST and 'apart.stl' in refused.message, refused.message
    assert '3 separate pieces, more than max_pieces = 2' in refused.message
    overlapping = tmp_path / 'overlapping.stl'
    trimesh.util.concatenate([trimesh.creation.box(bounds=[[0, 0, 0], [4, 1, 1]]),
                              trimesh.creation.box(bounds=[[0, 0, 0], [1, 4, 1]])]).export(overlapping)
    entries, loads = len(ros.node.meshes), ros.node.meshes.loads
    assert ros.set_parameter('max_planning_time', 1e-6).successful
    late = ros.plan(mesh_path=str(overlapping))
    assert (late.status, late.termination_reason) == (NOT_FOUND, 'time_limit'), late.message
    assert 'clean-up' in late.message and len(ros.node.meshes) == entries
    assert ros.set_parameter('max_planning_time', 5.0).successful
    assert ros.plan(mesh_path=str(overlapping), friction_coefficient=0.5).success
    assert ros.node.meshes.loads == loads + 1 and len(ros.node.meshes) == entries + 1
