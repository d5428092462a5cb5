"""formclosure-plan: Example 1 of the paper, --list-faces, options and aliases, exit codes, bad input."""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from formclosure_ros.cli.plan import build_parser, main, plan_options
from formclosure_ros.common.options import PLAN_OPTIONS, PlanOptions

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAPER_FACES = ['--faces', '0', '1', '2', '3']
# Example 1's random initial grip points (Approach 1).
PAPER_INITIAL = ['--initial=2,1.9,-1.8', '--initial=-1.9,2,-1.8', '--initial=1.5,1.8,2',
                 '--initial=1.9,-2,1.9']
ON_FACES = ['--initial=2,0,0', '--initial=0,2,0', '--initial=0,0,2', '--initial=0,-2,0']


@pytest.fixture(scope='module')
def CUBE(cube_path):
    return str(cube_path)


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _run_json(capsys, *argv):
    code, out, err = _run(capsys, *argv, '--json')
    return code, json.loads(out), err


def test_example1_good_initial_grasp_is_form_closure(capsys, CUBE):
    code, result, err = _run_json(capsys, CUBE, '--preset', 'paper', *PAPER_FACES)
    assert code == 0 and err == ''
    assert result['form_closure'] is True and result['status'] == 'form_closure'
    assert result['iterations'] == 0
    np.testing.assert_allclose(result['contact_points'], [[2, 0, 0], [0, 2, 0], [0, 0, 2], [0, -2, 0]],
                               atol=1e-3)
    assert [p['position'] for p in result['fingertip_poses']] == result['contact_points']
    for pose in result['fingertip_poses']:
        assert len(pose['orientation']) == 4
        assert np.linalg.norm(pose['orientation']) == pytest.approx(1.0)
    assert result['mesh'] == CUBE
    assert result['options'] == dict(PlanOptions.preset('paper').as_dict(), initial_points=None)
    assert result['options']['search_method'] == 'paper' and result['options']['torque_scale'] == 1.0
    assert result['face_indices'] == [0, 1, 2, 3]
    assert result['distance_history'][-1] < 0
    assert result['epsilon'] > 0 and result['center_of_mass_source'] == 'volume'
    assert result['timings']['solve'] > 0


def test_example1_random_initial_points_reach_form_closure(capsys, CUBE):
    code, result, _ = _run_json(capsys, CUBE, '--preset', 'paper', *PAPER_FACES, *PAPER_INITIAL)
    assert code == 0 and result['form_closure'] is True
    assert result['iterations'] == 9  # as the library gives with the paper's settings (see the README)
    assert result['distance_history'][0] > 0 > result['distance_history'][-1]
    assert result['options']['initial_points'][0] == [2.0, 1.9, -1.8]
    assert result['options']['search_method'] == 'paper'


def test_human_output(capsys, CUBE):
    code, out, err = _run(capsys, CUBE, '--preset', 'paper', *PAPER_FACES)
    assert code == 0 and err == ''
    for text in ('status: form_closure', 'message: form closure', 'position (2.0000, 0.0000, 0.0000)',
                 'orientation (', 'iterations: 0', '|PO| - |PQ|: -0.1', 'epsilon:', 'torque scale: 1',
                 'centre of mass: (0.0000, 0.0000, 0.0000) (volume)', 'solve time:', ' ms'):
        assert text in out, text


def test_no_flags_give_the_library_defaults():
    assert plan_options(build_parser().parse_args(['cube.obj'])) == PlanOptions()


def _flag_changing(opt):
    """Command-line words that set ``opt`` to a value other than its default."""
    flag = '--' + opt.name.replace('_', '-')
    if opt.type is bool:
        return ['--no-' + flag[2:]] if opt.default else [flag]
    if opt.type is str:
        return [flag, next(c for c in opt.choices if c != opt.default)]
    return [flag, str(opt.default + 1 if opt.type is int else opt.default * 0.5 or 0.5)]


def test_every_plan_option_is_a_flag_and_older_spellings_still_work():
    parser = build_parser()
    for opt in PLAN_OPTIONS:
        changed = plan_options(parser.parse_args(['cube.obj', *_flag_changing(opt)]))
        assert getattr(changed, opt.name) != opt.default, opt.name
        assert dataclasses.replace(changed, **{opt.name: opt.default}) == PlanOptions(), opt.name
    old = ['--mu', '0.3', '--method', 'paper', '--max-time', '2', '--restarts', '1', '--refine', '5',
           '--fingers', '3']
    new = ['--friction-coefficient', '0.3', '--search-method', 'paper', '--max-planning-time', '2',
           '--max-restarts', '1', '--refine-evaluations', '5', '--finger-count', '3']
    assert plan_options(parser.parse_args(['m.obj', *old])) == \
        plan_options(parser.parse_args(['m.obj', *new])) != PlanOptions()


def test_a_preset_lies_under_the_flags_given():
    parser = build_parser()
    options = plan_options(parser.parse_args(['m.obj', '--preset', 'paper', '--max-restarts', '2']))
    assert options == dataclasses.replace(PlanOptions.preset('paper'), max_restarts=2)
    assert options.search_method == 'paper' and options.torque_scale == 1.0


def test_auto_torque_scale_is_accepted_as_a_word():
    options = plan_options(build_parser().parse_args(['m.obj', '--torque-scale', 'auto']))
    assert options.torque_scale == 0.0 == PlanOptions().torque_scale


def test_a_closed_output_pipe_ends_quietly(CUBE, into_closed_pipe):
    proc = into_closed_pipe('formclosure_ros.cli.plan', CUBE, '--list-faces')
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ''


def test_list_faces_json(capsys, CUBE):
    code, faces, err = _run_json(capsys, CUBE, '--list-faces')
    assert code == 0 and err == ''
    assert len(faces) == 6
    normals = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [-1, 0, 0], [0, 0, -1]]
    for i, (face, normal) in enumerate(zip(faces, normals)):
        assert face['index'] == i
        np.testing.assert_allclose(face['normal'], normal, atol=1e-12)
        assert face['offset'] == pytest.approx(2.0)
        assert face['area'] == pytest.approx(16.0)
        np.testing.assert_allclose(face['centroid'], 2 * np.array(normal), atol=1e-12)
        assert face['convex'] is True and len(face['vertices']) == 4


def test_list_faces_text(capsys, CUBE):
    code, out, _ = _run(capsys, CUBE, '--list-faces')
    assert code == 0
    assert '6 faces' in out and len(out.splitlines()) == 9  # summary, surface, header, one line per face
    assert 'surface: 12 triangles, closed' in out


def test_refine_raises_epsilon(capsys, CUBE):
    start = ['--initial=2,1.9,-1.8', '--initial=-1.9,2,-1.8', '--initial=1.5,1.8,2', '--initial=1.9,-2,1.9']
    _, plain, _ = _run_json(capsys, CUBE, *PAPER_FACES, *start)
    code, refined, _ = _run_json(capsys, CUBE, *PAPER_FACES, *start, '--refine', 40)
    assert code == 0 and refined['form_closure']
    assert refined['epsilon'] > plain['epsilon'] > 0
    assert refined['options']['refine_evaluations'] == 40 and 'refine' in refined['timings']


def test_automatic_faces(capsys, CUBE):
    code, result, _ = _run_json(capsys, CUBE, '--fingers', 3, '--mu', 0.3)
    assert code == 0 and result['form_closure']
    assert len(set(result['face_indices'])) == 3 and len(result['contact_points']) == 3
    assert 'chosen automatically' in result['message']


def test_infeasible_faces_exit_1(capsys, CUBE):
    code, result, err = _run_json(capsys, CUBE, '--faces', 0, 1, 2, '--mu', 0.1)
    assert code == 1 and err == ''
    assert result['status'] == 'infeasible' and result['form_closure'] is False
    assert result['contact_points'] == []


def test_not_found_exit_1(capsys, CUBE):
    code, result, _ = _run_json(capsys, CUBE, *PAPER_FACES, *PAPER_INITIAL, '--preset', 'paper',
                                '--max-iterations', 2)
    assert code == 1 and result['status'] == 'not_found' and result['termination'] == 'iteration_limit'


# case -> (arguments, text the error line must contain); {tmp} is a scratch directory.
BAD_INPUTS = {
    'missing file': (['{tmp}/nope.obj', *PAPER_FACES], 'not found'),
    'directory': (['{tmp}', *PAPER_FACES], 'directory'),
    'text file': (['{tmp}/notes.txt', *PAPER_FACES], 'notes.txt'),
    'empty file': (['{tmp}/empty.obj', *PAPER_FACES], 'empty.obj'),
    'no mesh path': ([], 'MESH'),
    'face out of range': (['{cube}', '--faces', '0', '1', '2', '6'], 'face index 6'),
    'negative face': (['{cube}', '--faces', '-1', '1', '2', '3'], 'face index -1'),
    'mu 0': (['{cube}', *PAPER_FACES, '--mu', '0'], 'friction'),
    'mu -1': (['{cube}', *PAPER_FACES, '--mu', '-1'], 'friction'),
    'mu nan': (['{cube}', *PAPER_FACES, '--mu', 'nan'], 'friction'),
    'mu inf': (['{cube}', *PAPER_FACES, '--mu', 'inf'], 'friction'),
    'mu abc': (['{cube}', *PAPER_FACES, '--mu', 'abc'], '--mu'),
    'friction coefficient 0': (['{cube}', '--friction-coefficient', '0'], 'friction_coefficient'),
    'max planning time 0': (['{cube}', '--max-planning-time', '0'], 'max_planning_time'),
    'max time -1': (['{cube}', '--max-time', '-1'], 'max_planning_time'),
    'max iterations -1': (['{cube}', '--max-iterations', '-1'], 'max_iterations'),
    'boundary tol 0': (['{cube}', '--boundary-tol', '0'], 'boundary_tol'),
    'unknown preset': (['{cube}', '--preset', 'fast'], '--preset'),
    'unknown reading': (['{cube}', '--constraint11', 'maybe'], 'constraint11'),
    'cone edges 2': (['{cube}', *PAPER_FACES, '--cone-edges', '2'], 'cone_edges'),
    'step 0': (['{cube}', *PAPER_FACES, '--step-size', '0'], 'step_size'),
    'step -1': (['{cube}', *PAPER_FACES, '--step-size', '-1'], 'step_size'),
    'too few initial': (['{cube}', *PAPER_FACES, *ON_FACES[:3]], 'initial point'),
    'malformed initial': (['{cube}', *PAPER_FACES, '--initial=1,2', *ON_FACES[1:]], '--initial'),
    'point off face': (['{cube}', *PAPER_FACES, '--initial=1,1,1', *ON_FACES[1:]], 'off face 0'),
    'two faces': (['{cube}', '--faces', '0', '1'], 'fewer than 3'),
    'torque scale -1': (['{cube}', *PAPER_FACES, '--torque-scale', '-1'], 'torque_scale'),
    'torque scale abc': (['{cube}', *PAPER_FACES, '--torque-scale', 'abc'], '--torque-scale'),
    'initial without faces': (['{cube}', *ON_FACES], '--faces'),
    'two fingers': (['{cube}', '--fingers', '2'], 'finger_count'),
    'two fingers, new spelling': (['{cube}', '--finger-count', '2'], 'finger_count'),
    'negative seed': (['{cube}', *PAPER_FACES, '--seed', '-1'], '--seed'),
    'negative refine': (['{cube}', *PAPER_FACES, '--refine', '-1'], '--refine'),
    'unknown method': (['{cube}', *PAPER_FACES, '--method', 'fast'], '--method'),
    'unknown search method': (['{cube}', '--search-method', 'fast'], 'search_method'),
    'plot into missing dir': (['{cube}', *PAPER_FACES, '--plot', '{tmp}/no/x.png'], 'plot file'),
}


@pytest.mark.parametrize('case', sorted(BAD_INPUTS))
def test_bad_input_exit_2_one_line(case, capsys, tmp_path, CUBE):
    (tmp_path / 'notes.txt').write_text('this is not a mesh\n')
    (tmp_path / 'empty.obj').write_text('')
    argv, needle = BAD_INPUTS[case]
    code, out, err = _run(capsys, *(a.format(tmp=tmp_path, cube=CUBE) for a in argv))
    assert code == 2
    assert out == ''
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('formclosure-plan: error: ')
    assert needle in lines[0]


def test_fewer_than_three_faces_message(capsys, CUBE):
    _, _, err = _run(capsys, CUBE, '--faces', '0', '1')
    assert 'form closure is impossible with fewer than 3' in err


def test_module_entry_point_exit_code_and_single_stderr_line(CUBE):
    proc = subprocess.run([sys.executable, '-m', 'formclosure_ros.cli.plan', CUBE, *PAPER_FACES, '--mu', '0'],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ''
    assert len(proc.stderr.splitlines()) == 1
    assert proc.stderr.startswith('formclosure-plan: error: argument --friction-coefficient/--mu: '
                                  'friction_coefficient must be')


def test_plot_writes_png(capsys, tmp_path, CUBE):
    png = tmp_path / 'plan.png'
    code, out, _ = _run(capsys, CUBE, *PAPER_FACES, *PAPER_INITIAL, '--method', 'paper', '--json',
                        '--plot', png)
    assert code == 0
    json.loads(out)  # the plot adds nothing to stdout
    data = png.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    assert len(data) > 20_000


@pytest.mark.parametrize('mesh, scale', [('meshes/example1_cube.obj', (1.0,)),
                                         ('test/meshes/bracket_coacd.obj', (3.0, 0.5, 1.0))])
def test_the_plot_of_a_grasp_has_equal_axes_and_draws_the_fingertips(tmp_path, mesh, scale):
    """Equal scales on x, y and z however long the object (the bracket stretched 6 to 1), the view
    around the object, its contacts and fingertips; one history line per face set and start."""
    from formclosure_ros.cli.plotting import plot_plan
    from formclosure_ros.geometry.mesh import load_object
    from formclosure_ros.planning.request import plan_grasp
    obj = load_object(str(ROOT / mesh), scale=scale)
    options = PlanOptions(fingertip_radius=0.02 * obj.characteristic_length, ascent_patience=0)
    result = plan_grasp(obj, None, options)
    assert result.success, result.message
    fig = plot_plan(obj, result, options, tmp_path / 'plan.png')
    history, view = fig.axes
    spans = [np.ptp(limits) for limits in (view.get_xlim(), view.get_ylim(), view.get_zlim())]
    aspect = view.get_box_aspect()
    assert spans == pytest.approx([spans[0]] * 3) and aspect == pytest.approx([aspect[0]] * 3)
    for axis, limits in enumerate((view.get_xlim(), view.get_ylim(), view.get_zlim())):
        assert limits[0] <= obj.mesh.vertices[:, axis].min() and obj.mesh.vertices[:, axis].max() <= limits[1]
    labels = view.get_legend_handles_labels()[1]
    assert 'fingertips' in labels and 'contact points' in labels
    lines = {(r.face_indices, r.start) for r in result.history}
    assert len(history.get_lines()) == len(lines) + 1 + bool(any(r.form_closure for r in result.history))


def test_plot_without_matplotlib_is_bad_input_before_planning(capsys, tmp_path, CUBE, monkeypatch):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec',
                        lambda name, *args: None if name == 'matplotlib' else real(name, *args))
    code, out, err = _run(capsys, CUBE, '--plot', tmp_path / 'x.png')
    assert code == 2 and out == '' and 'needs matplotlib' in err and not (tmp_path / 'x.png').exists()


def test_plot_of_infeasible_plan(capsys, tmp_path, CUBE):
    png = tmp_path / 'infeasible.png'
    code, _, _ = _run(capsys, CUBE, '--faces', 0, 1, 2, '--plot', png)
    assert code == 1 and png.read_bytes()[:4] == b'\x89PNG'


def test_help_exits_0(capsys):
    code, out, _ = _run(capsys, '--help')
    assert code == 0 and 'formclosure-plan' in out and '--list-faces' in out


def test_ranked_grasps_in_the_json_and_the_report(capsys, CUBE):
    code, data, _ = _run_json(capsys, CUBE, '--grasps', '3', '--fingertip-radius', '0.5')
    assert code == 0 and data['form_closure'] and len(data['grasps']) == 3
    epsilons = [g['epsilon'] for g in data['grasps']]
    assert epsilons == sorted(epsilons, reverse=True)
    assert data['grasps'][0]['face_indices'] == data['face_indices']
    assert data['grasps'][0]['contact_points'] == data['contact_points']
    centres = np.array([p['position'] for p in data['fingertip_poses']])
    assert np.allclose(np.linalg.norm(centres - np.array(data['contact_points']), axis=1), 0.5)
    code, out, _ = _run(capsys, CUBE, '--grasps', '2')
    assert code == 0 and 'ranked grasps (best epsilon first):' in out and '\n  1: faces ' in out


def test_help_and_bad_arguments_do_not_import_the_solver():
    """--help and argument errors answer without the half second of trimesh/scipy imports."""
    code = ("import sys\nfrom formclosure_ros.cli.plan import main\n"
            "rc = main(['meshes/example1_cube.obj', '--friction-coefficient', '-1'])\n"  # bad input
            "print(rc, sorted(m for m in ('trimesh', 'scipy', 'osqp', 'highspy') if m in sys.modules))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    assert out.stdout.split('\n')[-2] == '2 []', out.stdout + out.stderr


def test_mesh_scale_puts_the_answer_in_the_scaled_units_and_says_what_the_object_is(capsys, tmp_path):
    import trimesh
    box = tmp_path / 'box_mm.stl'
    trimesh.creation.box(extents=(100.0, 60.0, 40.0)).export(box)
    code, mm, _ = _run_json(capsys, box, '--mu', '0.5')
    assert code == 0 and any('implausible in metres' in n for n in mm['object_notes'])
    assert mm['message'].endswith('; the object: ' + '; '.join(mm['object_notes']))
    code, metres, _ = _run_json(capsys, box, '--mu', '0.5', '--mesh-scale', '0.001')
    assert code == 0 and metres['object_notes'] == []
    assert np.allclose(np.asarray(metres['contact_points']) * 1000.0, mm['contact_points'], atol=1e-6)
    code, _, err = _run(capsys, box, '--mesh-scale', '1', '-1')
    assert code == 2 and err.startswith('formclosure-plan: error: mesh_scale must be 1 or 3 positive numbers')
    open_box = tmp_path / 'open_box.stl'
    whole = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    trimesh.Trimesh(whole.vertices, whole.faces[whole.face_normals[:, 2] < 0.5]).export(open_box)
    code, opened, _ = _run_json(capsys, open_box, '--mu', '0.5')
    assert code == 0 and opened['surface']['solid'] == 'open'
    assert opened['object_notes'] == ['the surface is open: torques are about its surface centroid, '
                                      'not a centre of mass']


def test_largest_body_plans_on_the_largest_of_bodies_that_do_not_touch(capsys, tmp_path):
    import trimesh
    knob = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    knob.apply_translation((0.3, 0, 0))
    path = tmp_path / 'two.stl'
    trimesh.util.concatenate([trimesh.creation.box(extents=(0.1, 0.1, 0.1)), knob]).export(path)
    code, _, err = _run(capsys, path)
    assert code == 2 and 'bodies that do not touch' in err and 'largest_body' in err
    code, result, _ = _run_json(capsys, path, '--largest-body', '--mu', '0.5')
    assert code == 0 and result['surface']['left_out'][0].endswith('does not touch the largest')


def _box_file(tmp_path):
    import trimesh
    path = tmp_path / 'box.stl'
    trimesh.creation.box(extents=(0.12, 0.08, 0.05)).export(path)
    return str(path)


def test_a_support_plane_keeps_every_contact_off_the_table(capsys, tmp_path):
    box = _box_file(tmp_path)
    code, result, err = _run_json(capsys, box, '--mu', '0.5', '--grasps', '4', '--fingertip-radius', '0.005',
                                  '--approach-distance', '0.03', '--support-plane', '0', '0', '1', '0.025')
    assert code == 0, err
    assert result['scene'] == '1 support plane(s), 0 collision object(s) of 0 shape(s)'
    lowest = min(min(p[2] for p in g['contact_points']) for g in result['grasps'])
    assert lowest > -0.025 + 0.005 and len(result['grasps']) == 4
    assert result['options']['approach_distance'] == 0.03


def test_resting_plans_for_the_most_stable_pose(capsys, tmp_path):
    code, result, err = _run_json(capsys, _box_file(tmp_path), '--mu', '0.5', '--grasps', '3', '--resting')
    assert code == 0, err
    a, b, c, d = result['resting']['support_plane']
    assert abs(c) == pytest.approx(1.0) and d == pytest.approx(0.025)   # on one of its two largest faces
    for grasp in result['grasps']:
        heights = [a * p[0] + b * p[1] + c * p[2] + d for p in grasp['contact_points']]
        assert min(heights) >= 0.01 * np.linalg.norm([0.06, 0.04, 0.025]) - 1e-12   # 1% of its size above


def test_a_scene_file_and_its_errors(capsys, tmp_path):
    box = _box_file(tmp_path)
    scene = tmp_path / 'scene.yaml'
    scene.write_text('collision_objects:\n  - id: wall\n    pose: {position: [0.08, 0, 0]}\n'
                     '    primitives: [{type: box, dimensions: [0.01, 0.3, 0.3]}]\n')
    code, result, err = _run_json(capsys, box, '--mu', '0.5', '--grasps', '3', '--fingertip-radius', '0.005',
                                  '--approach-distance', '0.03', '--scene', str(scene))
    assert code == 0, err
    assert all(max(p[0] for p in g['contact_points']) < 0.06 - 1e-9 for g in result['grasps'])
    scene.write_text('collision_objects:\n  - id: wall\n    primitives: [{type: box, dimensions: [1]}]\n')
    code, out, err = _run(capsys, box, '--scene', str(scene))
    assert code == 2 and err.count('\n') == 1 and "'wall': a box has 3 positive dimensions" in err
