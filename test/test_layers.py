"""The layout: each layer imports only the layers before it, and the ROS-free ones import no ROS."""

import ast
import json
import pathlib
import subprocess
import sys

import pytest

import formclosure_ros

PACKAGE = pathlib.Path(formclosure_ros.__file__).resolve().parent
#: Each layer and the layers it may import.
ALLOWED = {
    'common': {'common'},
    'geometry': {'common', 'geometry'},
    'solver': {'common', 'geometry', 'solver'},
    'scene': {'common', 'geometry', 'solver', 'scene'},
    'hand': {'common', 'geometry', 'solver', 'scene', 'hand'},
    'planning': {'common', 'geometry', 'solver', 'scene', 'hand', 'planning'},
    'catalogue': {'common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue'},
    'cli': {'common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'cli'},
    'ros': {'common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'ros'},
    'benchmarks': {'common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'ros',
                   'benchmarks'},
}
ROS_FREE = ('common', 'geometry', 'solver', 'scene', 'hand', 'planning', 'catalogue', 'cli')


def _modules(layer):
    return sorted(p for p in (PACKAGE / layer).rglob('*.py'))


def _module_name(path):
    return '.'.join(path.relative_to(PACKAGE.parent).with_suffix('').parts).removesuffix('.__init__')


def _is_ros(name):
    top = name.split('.')[0]
    return (top in ('rclpy', 'rcl', 'rcl_interfaces', 'rcutils', 'rpyutils', 'builtin_interfaces',
                    'ament_index_python', 'launch', 'launch_ros', 'message_filters')
            or top.startswith(('rosidl', 'rmw', 'tf2', 'ros2'))
            or top.endswith(('_msgs', '_interfaces', '_srvs'))
            or name.startswith('formclosure_ros.ros'))


def _imports(path):
    """Absolute names of every module a file imports (anywhere in it, functions included)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{path}: relative import; write the layer out'
            names.append(node.module)
    return names


def test_every_module_is_in_a_layer():
    loose = [p.name for p in PACKAGE.glob('*.py') if p.name != '__init__.py']
    assert not loose, f'modules outside the layers: {loose}'
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / '__init__.py').exists()} == set(ALLOWED)


@pytest.mark.parametrize('layer', sorted(ALLOWED))
def test_a_layer_imports_only_the_layers_before_it(layer):
    wrong = {}
    for path in _modules(layer):
        for name in _imports(path):
            parts = name.split('.')
            if parts[0] == 'formclosure_ros' and len(parts) > 1 and parts[1] not in ALLOWED[layer]:
                wrong.setdefault(_module_name(path), []).append(name)
            if layer in ROS_FREE and _is_ros(name):
                wrong.setdefault(_module_name(path), []).append(name)
    assert not wrong, wrong


def test_the_ros_free_layers_load_no_ros_module_when_they_plan(cube_path):
    """In a fresh interpreter: import every ROS-free module, plan Example 1, list what got loaded."""
    modules = [_module_name(p) for layer in ROS_FREE for p in _modules(layer)]
    code = (
        'import importlib, json, sys\n'
        f'for m in {modules!r}: importlib.import_module(m)\n'
        'from formclosure_ros import plan_grasp, load_object\n'
        f'r = plan_grasp(load_object({str(cube_path)!r}), [0, 1, 2, 3])\n'
        'print(json.dumps({"success": r.success, "modules": sorted(sys.modules)}))\n'
    )
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True,
                         timeout=120)
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert loaded['success']
    assert [m for m in loaded['modules'] if _is_ros(m)] == []


def test_the_public_api_is_importable_from_the_package():
    namespace = {}
    exec('from formclosure_ros import *', namespace)
    assert set(formclosure_ros.__all__) <= set(namespace)
    from formclosure_ros.common.options import PlanOptions
    from formclosure_ros.solver.planner import GraspPlanner
    assert namespace['PlanOptions'] is PlanOptions and namespace['GraspPlanner'] is GraspPlanner
    for name in formclosure_ros.__all__:  # the API is the ROS-free layers'
        defined_in = getattr(namespace[name], '__module__', None) or formclosure_ros._API[name]
        assert defined_in.split('.')[1] in ('common', 'geometry', 'solver', 'scene', 'planning'), name
    with pytest.raises(AttributeError):
        formclosure_ros.no_such_name


def _package_modules():
    """Every module of the package, by name, with its path."""
    return {_module_name(p): p for p in PACKAGE.rglob('*.py')}


def _imported_modules(path, modules):
    """The package's modules a file imports, anywhere in it (``from pkg import module`` included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith('formclosure_ros'):
            for alias in node.names:
                child = f'{node.module}.{alias.name}'
                found.add(child if child in modules else node.module)
    return found & set(modules)


def test_no_module_imports_itself_through_others():
    """No import circle, lazy imports in functions included: the graph of module imports is acyclic."""
    modules = _package_modules()
    graph = {name: _imported_modules(path, modules) - {name} for name, path in modules.items()}
    done, on_path, circles = set(), [], []

    def visit(name):
        if name in on_path:
            circles.append(on_path[on_path.index(name):] + [name])
            return
        if name in done:
            return
        on_path.append(name)
        for other in sorted(graph[name]):
            visit(other)
        on_path.pop()
        done.add(name)

    for name in sorted(graph):
        visit(name)
    assert not circles, circles


def test_no_private_name_is_imported_from_another_module():
    wrong = []
    for name, path in _package_modules().items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom) and (node.module or '').startswith('formclosure_ros'):
                wrong += [f'{name}: {node.module}.{a.name}' for a in node.names
                          if a.name.startswith('_') and not a.name.startswith('__')]
    assert not wrong, wrong


def test_no_module_only_passes_on_what_another_defines():
    """A shim (imports and ``__all__``, nothing of its own) hides where a name lives: none is kept."""
    shims = []
    for name, path in _package_modules().items():
        if path.name == '__init__.py':
            continue
        body = [n for n in ast.parse(path.read_text()).body
                if not (isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))]  # the docstring
        own = [n for n in body if not isinstance(n, (ast.Import, ast.ImportFrom))
               and not (isinstance(n, ast.Assign)
                        and [getattr(t, 'id', '') for t in n.targets] == ['__all__'])]
        if not own:
            shims.append(name)
    assert not shims, shims
