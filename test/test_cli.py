"""The formclosure-plan command line: Example 1 of the paper, --list-faces, exit codes, bad input, --plot."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from formclosure_ros.cli.main import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
CUBE = str(ROOT / 'meshes' / 'example1_cube.obj')
PAPER_FACES = ['--faces', '0', '1', '2', '3']
# Example 1's random initial grip points (Approach 1).
PAPER_INITIAL = ['--initial=2,1.9,-1.8', '--initial=-1.9,2,-1.8', '--initial=1.5,1.8,2',
                 '--initial=1.9,-2,1.9']
ON_FACES = ['--initial=2,0,0', '--initial=0,2,0', '--initial=0,0,2', '--initial=0,-2,0']


def _run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _run_json(capsys, *argv):
    code, out, err = _run(capsys, *argv, '--json')
    return code, json.loads(out), err


def test_example1_good_initial_grasp_is_form_closure(capsys):
    code, result, err = _run_json(capsys, CUBE, *PAPER_FACES, '--mu', '0.1')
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
    assert result['options']['friction_coefficient'] == 0.1
    assert result['options']['cone_edges'] == 8 and result['options']['method'] == 'adaptive'
    assert result['options']['initial_points'] is None
    assert result['face_indices'] == [0, 1, 2, 3]
    assert result['distance_history'][-1] < 0
    assert result['epsilon'] > 0 and result['center_of_mass_source'] == 'volume'
    assert result['timings']['solve'] > 0


def test_example1_random_initial_points_reach_form_closure(capsys):
    code, result, _ = _run_json(capsys, CUBE, *PAPER_FACES, *PAPER_INITIAL, '--method', 'paper',
                                '--step-size', '0.5')
    assert code == 0 and result['form_closure'] is True
    assert 1 <= result['iterations'] <= 12
    assert result['distance_history'][0] > 0 > result['distance_history'][-1]
    assert result['options']['initial_points'][0] == [2.0, 1.9, -1.8]
    assert result['options']['method'] == 'paper'


def test_human_output(capsys):
    code, out, err = _run(capsys, CUBE, *PAPER_FACES)
    assert code == 0 and err == ''
    for text in ('status: form_closure', 'message: form closure', 'position (2.0000, 0.0000, 0.0000)',
                 'orientation (', 'iterations: 0', '|PO| - |PQ|: -0.1', 'epsilon:', 'torque scale: 1',
                 'centre of mass: (0.0000, 0.0000, 0.0000) (volume)', 'solve time:', ' ms'):
        assert text in out, text


def test_list_faces_json(capsys):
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


def test_list_faces_text(capsys):
    code, out, _ = _run(capsys, CUBE, '--list-faces')
    assert code == 0
    assert '6 faces' in out and len(out.splitlines()) == 8  # summary, header, one line per face


def test_refine_raises_epsilon(capsys):
    start = ['--initial=2,1.9,-1.8', '--initial=-1.9,2,-1.8', '--initial=1.5,1.8,2', '--initial=1.9,-2,1.9']
    _, plain, _ = _run_json(capsys, CUBE, *PAPER_FACES, *start)
    code, refined, _ = _run_json(capsys, CUBE, *PAPER_FACES, *start, '--refine', 40)
    assert code == 0 and refined['form_closure']
    assert refined['epsilon'] > plain['epsilon'] > 0
    assert refined['options']['refine_evaluations'] == 40 and 'refine' in refined['timings']


def test_automatic_faces(capsys):
    code, result, _ = _run_json(capsys, CUBE, '--fingers', 3, '--mu', 0.3)
    assert code == 0 and result['form_closure']
    assert len(set(result['face_indices'])) == 3 and len(result['contact_points']) == 3
    assert 'chosen automatically' in result['message']


def test_infeasible_faces_exit_1(capsys):
    code, result, err = _run_json(capsys, CUBE, '--faces', 0, 1, 2, '--mu', 0.1)
    assert code == 1 and err == ''
    assert result['status'] == 'infeasible' and result['form_closure'] is False
    assert result['contact_points'] == []


def test_not_found_exit_1(capsys):
    code, result, _ = _run_json(capsys, CUBE, *PAPER_FACES, *PAPER_INITIAL, '--method', 'paper',
                                '--max-iterations', 2)
    assert code == 1 and result['status'] == 'not_found' and result['termination'] == 'iteration_limit'


# case -> (arguments, text the error line must contain); {tmp} is a scratch directory.
BAD_INPUTS = {
    'missing file': (['{tmp}/nope.obj', *PAPER_FACES], 'not found'),
    'directory': (['{tmp}', *PAPER_FACES], 'directory'),
    'text file': (['{tmp}/notes.txt', *PAPER_FACES], 'notes.txt'),
    'empty file': (['{tmp}/empty.obj', *PAPER_FACES], 'empty.obj'),
    'no mesh path': ([], 'MESH'),
    'face out of range': ([CUBE, '--faces', '0', '1', '2', '6'], 'face index 6'),
    'negative face': ([CUBE, '--faces', '-1', '1', '2', '3'], 'face index -1'),
    'mu 0': ([CUBE, *PAPER_FACES, '--mu', '0'], 'friction'),
    'mu -1': ([CUBE, *PAPER_FACES, '--mu', '-1'], 'friction'),
    'mu nan': ([CUBE, *PAPER_FACES, '--mu', 'nan'], 'friction'),
    'mu inf': ([CUBE, *PAPER_FACES, '--mu', 'inf'], 'friction'),
    'mu abc': ([CUBE, *PAPER_FACES, '--mu', 'abc'], '--mu'),
    'cone edges 2': ([CUBE, *PAPER_FACES, '--cone-edges', '2'], 'cone_edges'),
    'step 0': ([CUBE, *PAPER_FACES, '--step-size', '0'], 'step size'),
    'step -1': ([CUBE, *PAPER_FACES, '--step-size', '-1'], 'step size'),
    'too few initial': ([CUBE, *PAPER_FACES, *ON_FACES[:3]], 'initial point'),
    'malformed initial': ([CUBE, *PAPER_FACES, '--initial=1,2', *ON_FACES[1:]], '--initial'),
    'point off face': ([CUBE, *PAPER_FACES, '--initial=1,1,1', *ON_FACES[1:]], 'off face 0'),
    'two faces': ([CUBE, '--faces', '0', '1'], 'fewer than 3'),
    'torque scale 0': ([CUBE, *PAPER_FACES, '--torque-scale', '0'], 'torque scale'),
    'torque scale abc': ([CUBE, *PAPER_FACES, '--torque-scale', 'abc'], '--torque-scale'),
    'initial without faces': ([CUBE, *ON_FACES], '--faces'),
    'two fingers': ([CUBE, '--fingers', '2'], 'fewer than 3'),
    'negative seed': ([CUBE, *PAPER_FACES, '--seed', '-1'], '--seed'),
    'negative refine': ([CUBE, *PAPER_FACES, '--refine', '-1'], '--refine'),
    'unknown method': ([CUBE, *PAPER_FACES, '--method', 'fast'], '--method'),
    'plot into missing dir': ([CUBE, *PAPER_FACES, '--plot', '{tmp}/no/x.png'], 'plot file'),
}


@pytest.mark.parametrize('case', sorted(BAD_INPUTS))
def test_bad_input_exit_2_one_line(case, capsys, tmp_path):
    (tmp_path / 'notes.txt').write_text('this is not a mesh\n')
    (tmp_path / 'empty.obj').write_text('')
    argv, needle = BAD_INPUTS[case]
    code, out, err = _run(capsys, *(a.format(tmp=tmp_path) for a in argv))
    assert code == 2
    assert out == ''
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith('formclosure-plan: error: ')
    assert needle in lines[0]


def test_fewer_than_three_faces_message(capsys):
    _, _, err = _run(capsys, CUBE, '--faces', '0', '1')
    assert 'form closure is impossible with fewer than 3' in err


def test_module_entry_point_exit_code_and_single_stderr_line():
    proc = subprocess.run([sys.executable, '-m', 'formclosure_ros.cli.main', CUBE, *PAPER_FACES, '--mu', '0'],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ''
    assert len(proc.stderr.splitlines()) == 1
    assert proc.stderr.startswith('formclosure-plan: error: friction coefficient')


def test_plot_writes_png(capsys, tmp_path):
    png = tmp_path / 'plan.png'
    code, out, _ = _run(capsys, CUBE, *PAPER_FACES, *PAPER_INITIAL, '--method', 'paper', '--json',
                        '--plot', png)
    assert code == 0
    json.loads(out)  # the plot adds nothing to stdout
    data = png.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    assert len(data) > 20_000


def test_plot_of_infeasible_plan(capsys, tmp_path):
    png = tmp_path / 'infeasible.png'
    code, _, _ = _run(capsys, CUBE, '--faces', 0, 1, 2, '--plot', png)
    assert code == 1 and png.read_bytes()[:4] == b'\x89PNG'


def test_help_exits_0(capsys):
    code, out, _ = _run(capsys, '--help')
    assert code == 0 and 'formclosure-plan' in out and '--list-faces' in out
