"""Package hygiene: flake8 clean (as ament_flake8 checks) and every import declared in package.xml.

Run dependencies (``exec_depend``) are exactly what the library, the CLI and the node import; what only
the optional parts (the CLI's figure, the benchmarks) and the tests import is a ``test_depend`` and, for
the optional parts, a setup.py extra.
"""
import ast
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = 'formclosure_ros'
#: Files of the package that are optional (not imported by the library, the CLI's plan or the node).
OPTIONAL = ('formclosure_ros/cli/plotting.py', 'formclosure_ros/benchmarks/')

# Top-level import name -> rosdep key / ROS package name in package.xml, and its pip name.
# A module not listed here must be a ROS package of the same name (e.g. std_msgs).
MODULE_TO_KEY = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'matplotlib': 'python3-matplotlib',
    'psutil': 'python3-psutil',
    'yaml': 'python3-yaml',
    'trimesh': 'python3-trimesh-pip',
    'osqp': 'python3-osqp-pip',
    'highspy': 'python3-highspy-pip',
    'pytest': 'python3-pytest',
    'dask': 'python3-dask',
    'distributed': 'python3-distributed',
    'pyarrow': 'python3-pyarrow-pip',
    'igl': 'python3-libigl-pip',
}
#: Run dependencies that a library of ours loads for us, not imported by name: key -> what loads it.
INDIRECT = {'python3-manifold3d-pip': 'trimesh.boolean.union(engine="manifold") in geometry/surface.py',
            'python3-networkx': 'trimesh.repair.fix_normals in geometry/mesh.py and geometry/surface.py',
            'python3-charset-normalizer': "trimesh's parsers of text mesh files (ASCII STL, OBJ)",
            'python3-rtree': 'trimesh.proximity.closest_point in geometry/surface.py',
            'lifecycle_msgs': 'rclpy.lifecycle (the managed node, ros/node.py)',
            'launch_xml': 'launch/grasp_planner.launch.xml (the XML front end of ros2 launch)',
            'rviz2': 'launch/grasp_planner.launch.* with rviz:=true'}
PIP_NAMES = {'matplotlib': 'matplotlib', 'psutil': 'psutil', 'yaml': 'pyyaml', 'pytest': 'pytest'}


def test_flake8_clean():
    targets = [p for p in (PACKAGE, 'test', 'setup.py', 'tools') if (ROOT / p).exists()]
    proc = subprocess.run(
        [sys.executable, '-m', 'flake8', '--max-line-length', '110', *targets],
        cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, 'flake8 found problems:\n' + proc.stdout + proc.stderr


def _declared(*tags):
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    return {el.text.strip() for tag in tags for el in root.iter(tag)}


#: The tests' own helper modules (e.g. ``test/ros/node_testing.py``), imported by name from their folder.
TEST_MODULES = frozenset(p.stem for p in (ROOT / 'test').rglob('*.py'))


def _third_party_imports(paths):
    """Map each top-level non-stdlib module imported by ``paths`` to the files importing it."""
    found = {}
    for path in paths:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top in (PACKAGE, '__future__') or top in sys.stdlib_module_names or top in TEST_MODULES:
                    continue
                found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def _files():
    package = sorted((ROOT / PACKAGE).rglob('*.py'))
    optional = [p for p in package if str(p.relative_to(ROOT)).startswith(OPTIONAL)]
    runtime = [p for p in package if p not in optional] + sorted((ROOT / 'launch').glob('*.launch.py'))
    return runtime, optional, sorted((ROOT / 'test').rglob('*.py'))


def _keys(imports):
    return {MODULE_TO_KEY.get(module, module) for module in imports}


def test_run_dependencies_are_exactly_what_the_runtime_imports():
    runtime, _, _ = _files()
    imports = _third_party_imports(runtime)
    exec_depends = _declared('depend', 'exec_depend')
    missing = {m: sorted(f) for m, f in imports.items() if MODULE_TO_KEY.get(m, m) not in exec_depends}
    assert not missing, f'imported at run time but not an exec_depend of package.xml: {missing}'
    unused = exec_depends - _keys(imports) - set(INDIRECT)
    assert not unused, f'exec_depend that nothing at run time imports (make it a test_depend?): {unused}'


def test_optional_parts_and_tests_declare_what_they_import():
    _, optional, tests = _files()
    declared = _declared('depend', 'exec_depend', 'test_depend')
    for paths in (optional, tests):
        missing = {m: sorted(f) for m, f in _third_party_imports(paths).items()
                   if MODULE_TO_KEY.get(m, m) not in declared}
        assert not missing, f'imported but not declared in package.xml: {missing}'


def test_optional_imports_are_setup_py_extras():
    _, optional, _ = _files()
    runtime_keys = _declared('depend', 'exec_depend')
    tree = ast.parse((ROOT / 'setup.py').read_text())
    extras = next(kw.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                  for kw in node.keywords if kw.arg == 'extras_require')
    pip_names = {name for value in ast.literal_eval(extras).values() for name in value}
    for module in _third_party_imports(optional):
        if MODULE_TO_KEY.get(module, module) not in runtime_keys:
            assert PIP_NAMES[module] in pip_names, module


def test_package_xml_declares_the_interfaces_and_runtime():
    declared = _declared('depend', 'exec_depend')
    for key in ('rclpy', 'geometry_msgs', 'formclosure_interfaces', 'ament_index_python',
                'python3-numpy', 'python3-scipy', 'python3-trimesh-pip', 'python3-osqp-pip'):
        assert key in declared, key
