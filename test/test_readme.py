"""The README and docs/: generated tables up to date, links that resolve, the example client's names."""

import ast
import importlib.util
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / 'README.md'
DOCS = sorted((ROOT / 'docs').glob('*.md'))
PACKAGE = ROOT / 'formclosure_ros'


def _tool():
    spec = importlib.util.spec_from_file_location('update_readme', ROOT / 'tools' / 'update_readme.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # defines functions only; main() runs under __main__
    return module


TOOL = _tool()
STALE = 'stale: run `python tools/update_readme.py` (a module added, renamed or re-described)'


def _generated_part(path):
    text = path.read_text()
    start, stop = TOOL.between(text, TOOL.LAYOUT_BEGIN, TOOL.LAYOUT_END, path.name)
    return text[start:stop]


def test_the_readme_layout_is_the_packages():
    assert _generated_part(README) == TOOL.package_table(), f'README.md {STALE}'


def test_docs_layout_is_the_modules():
    assert _generated_part(ROOT / 'docs' / 'layout.md') == TOOL.module_table(), f'docs/layout.md {STALE}'


def test_every_module_and_package_is_listed():
    layout = _generated_part(ROOT / 'docs' / 'layout.md')
    readme = _generated_part(README)
    for path in PACKAGE.rglob('*'):
        if path.suffix not in ('.py', '.c') or '__pycache__' in path.parts or path.parent == PACKAGE:
            continue
        name = path.relative_to(PACKAGE).as_posix()
        if path.name == '__init__.py':
            assert f'`{path.parent.name}/`' in readme, f'package {path.parent.name}/ missing: {STALE}'
        else:
            assert f'| `{name}` |' in layout, f'{name} missing from docs/layout.md: {STALE}'


def test_the_generator_refuses_a_module_without_a_docstring(tmp_path):
    bare = tmp_path / 'bare.py'
    bare.write_text('x = 1\n')
    with pytest.raises(SystemExit, match='no docstring'):
        TOOL.summary(bare)
    described = tmp_path / 'described.py'
    described.write_text('"""Holds ``x`` for :mod:`~formclosure_ros.solver.qp`: |a|.\n\nMore."""\n')
    assert TOOL.summary(described) == 'Holds `x` for `qp`: \\|a\\|.'


def _slug(heading):
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def _anchors(path):
    text = re.sub(r'```.*?```', '', path.read_text(), flags=re.S)
    seen, anchors = {}, set()
    for heading in re.findall(r'^#+ (.+)$', text, flags=re.M):
        slug = _slug(heading)
        anchors.add(slug if slug not in seen else f'{slug}-{seen[slug]}')
        seen[slug] = seen.get(slug, 0) + 1
    return anchors


@pytest.mark.parametrize('path', [README, *DOCS], ids=lambda p: p.name)
def test_links_resolve(path):
    text = re.sub(r'```.*?```', '', path.read_text(), flags=re.S)
    for target in re.findall(r'\]\(([^)\s]+)\)', text):
        if re.match(r'[a-z]+://', target):
            continue
        file, _, anchor = target.partition('#')
        linked = (path.parent / file).resolve() if file else path
        assert linked.exists(), f'{path.name}: link to {target}: no such file'
        if anchor:
            assert anchor in _anchors(linked), f'{path.name}: link to {target}: no such heading'


def test_the_readme_is_for_users():
    text = README.read_text()
    assert len(text.splitlines()) <= 420, 'README.md grew past ~400 lines: move reference text to docs/'
    assert not re.search(r'\b20\d\d-\d\d-\d\d\b', text), 'dated figures belong in docs/benchmarks.md'
    for doc in DOCS:
        assert f'](docs/{doc.name})' in text, f'README.md does not link docs/{doc.name}'


def _ros_sources():
    return '\n'.join(p.read_text() for p in sorted((PACKAGE / 'ros').glob('*.py')))


def test_the_example_client_names_what_the_node_offers():
    blocks = re.findall(r'```python\n(.*?)```', README.read_text(), flags=re.S)
    client = next(b for b in blocks if 'create_client' in b)
    ast.parse(client)  # a complete program
    assert "if __name__ == '__main__':" in client
    sources = _ros_sources()
    assert re.search(r"NODE_NAME = '(\w+)'", sources).group(1) == 'grasp_planner'
    for service in re.findall(r"'/grasp_planner/(\w+)'", client):
        assert f"'~/{service}'" in sources, f'the client calls /grasp_planner/{service}: no node part has it'


#: Services of the managed node that rclpy.lifecycle creates (test_lifecycle.py checks the node offers them).
LIFECYCLE_SERVICES = {'change_state', 'get_state', 'get_available_states', 'get_available_transitions',
                      'get_transition_graph'}


def test_the_readme_names_what_the_node_offers():
    text = README.read_text()
    sources = _ros_sources()
    names = set(re.findall(r'`~/(\w+)`', text))
    assert {'plan_grasp', 'list_faces', 'compute_grasp', 'fingertip_poses', 'iteration_diagnostics',
            'markers'} <= names
    for name in names - LIFECYCLE_SERVICES:
        assert f"'~/{name}'" in sources, f'README.md names ~/{name}, which the node does not offer'


def test_the_readme_picture_is_a_verified_grasp_drawn_headless_by_make_figure(tmp_path):
    """``make figure`` runs tools/readme_figure.py; it plans a grasp that the independent checks pass and
    writes a picture that is not blank; the README shows the committed one near its top."""
    from matplotlib.image import imread

    from formclosure_ros.solver.verification import fingertip_problems, grasp_problems
    spec = importlib.util.spec_from_file_location('readme_figure', ROOT / 'tools' / 'readme_figure.py')
    figure = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figure)
    result, fig = figure.render(tmp_path / 'figure.png')
    obj = figure.bottle()
    assert result.success and len(result.grasps) == figure.OPTIONS.max_grasps
    assert not grasp_problems(obj, result, figure.OPTIONS)
    scene = figure.Scene().with_support(figure.TABLE)
    assert not fingertip_problems(obj, result.face_indices, result.contact_points, figure.OPTIONS, scene)
    assert f'epsilon {result.epsilon:.3g}' in fig.axes[0].get_title()
    pixels = imread(tmp_path / 'figure.png')
    assert pixels.shape[:2] == (650, 750) and pixels[..., :3].std() > 0.05
    makefile = (ROOT / 'Makefile').read_text()
    assert re.search(r'^figure: venv\n\t\$\(PY\) tools/readme_figure\.py docs/images/ranked-grasp\.png '
                     r'docs/images/hand-grasp\.png$', makefile, flags=re.M)
    top = '\n'.join(README.read_text().splitlines()[:20])
    assert '](docs/images/ranked-grasp.png)' in top
    assert (ROOT / 'docs' / 'images' / 'ranked-grasp.png').is_file()


def test_the_readme_hand_picture_is_a_hand_grasp_checked_from_the_urdf(tmp_path):
    """The hand picture of ``make figure``: the four-finger test hand on the can, each fingertip ball on its
    contact by a Pinocchio model of the file, the closure by the margin LP, the picture not blank and in
    the README."""
    import numpy as np
    import pinocchio as pin
    from matplotlib.image import imread

    from formclosure_ros.solver.verification import contact_problems
    spec = importlib.util.spec_from_file_location('readme_figure', ROOT / 'tools' / 'readme_figure.py')
    figure = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figure)
    result, fig = figure.render_hand(tmp_path / 'hand.png')
    assert result.success and result.hand is not None
    urdf = ROOT / 'hands' / 'four_finger_hand.urdf'
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    data = model.createData()
    h = result.hand
    pin.framesForwardKinematics(model, data, np.concatenate([h.position, h.orientation, h.positions]))
    centres = np.array([data.oMf[model.getFrameId(link)].translation for link in h.fingers])
    assert np.abs(np.linalg.norm(centres - result.contact_points, axis=1) - 0.009).max() < 1e-3
    assert not contact_problems(figure.can(), result.face_indices, result.contact_points, result.torque_scale,
                                figure.HAND_OPTIONS)
    pixels = imread(tmp_path / 'hand.png')
    assert pixels.shape[:2] == (650, 750) and pixels[..., :3].std() > 0.05
    assert '](docs/images/hand-grasp.png)' in README.read_text()
    assert (ROOT / 'docs' / 'images' / 'hand-grasp.png').is_file()
