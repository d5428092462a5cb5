"""Package hygiene: flake8 clean (as ament_flake8 checks) and imports declared in package.xml."""
import ast
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = 'formclosure_ros'

# Top-level import name -> rosdep key / ROS package name in package.xml.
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
}

DEPEND_TAGS = ('depend', 'exec_depend', 'build_export_depend')


def test_flake8_clean():
    targets = [p for p in (PACKAGE, 'test', 'setup.py', 'tools') if (ROOT / p).exists()]
    proc = subprocess.run(
        [sys.executable, '-m', 'flake8', '--max-line-length', '110', *targets],
        cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, 'flake8 found problems:\n' + proc.stdout + proc.stderr


def _declared_dependencies():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == PACKAGE
    return {el.text.strip() for tag in DEPEND_TAGS for el in root.iter(tag)}


def _third_party_imports():
    """Map each top-level non-stdlib module imported by formclosure_ros/*.py to the files importing it."""
    found = {}
    for path in sorted((ROOT / PACKAGE).rglob('*.py')):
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
                if top == PACKAGE or top in sys.stdlib_module_names or top == '__future__':
                    continue
                found.setdefault(top, set()).add(path.name)
    return found


def test_imports_are_declared_in_package_xml():
    declared = _declared_dependencies()
    missing = {
        module: sorted(files) for module, files in _third_party_imports().items()
        if MODULE_TO_KEY.get(module, module) not in declared
    }
    assert not missing, (
        'modules imported but not declared in package.xml (add the dependency, or a '
        'MODULE_TO_KEY entry in test/test_package_lint.py): %s' % missing)


def test_package_xml_declares_the_interfaces_and_runtime():
    declared = _declared_dependencies()
    for key in ('rclpy', 'geometry_msgs', 'formclosure_interfaces', 'ament_index_python',
                'python3-numpy', 'python3-scipy', 'python3-trimesh-pip', 'python3-osqp-pip'):
        assert key in declared, key
