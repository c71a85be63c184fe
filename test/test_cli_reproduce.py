"""`moirl reproduce --tasks pm1` writes report.md, report.json and the Fig. 2-like PNG.

report.json holds the learn keys per task and algorithm.
"""

import json

from moirl_ros import cli
import numpy as np
from sim_bridge.mujoco_sim import PATH_COLOURS

LEARN_KEYS = {'task', 'iterations', 'oc_solves', 'wall_time_s', 'cost_ratio',
              'feature_distance', 'goal_distance', 'collisions',
              'generalization_success_rate', 'weights',
              'guided_cost_ratio', 'guided_collisions', 'joint_limit_violation'}


def test_reproduce_pm1_writes_the_report(tmp_path, capsys):
    out = tmp_path / 'rep'
    assert cli.main(['reproduce', '--tasks', 'pm1', '--out', str(out), '--rollouts', '1']) == 0
    printed = capsys.readouterr().out
    for label in ('MO-IRL', 'IS-IRL', 'PI2-IRL'):
        assert f'[pm1] {label}' in printed          # one progress line per algorithm
    data = json.loads((out / 'report.json').read_text())
    runs = data['tasks']['pm1']
    assert set(runs) == {'mo', 'is', 'pi2'}
    for algo, entry in runs.items():
        assert LEARN_KEYS <= set(entry), algo
        assert entry['task'] == 'pm1' and entry['algorithm'] == algo
        assert entry['samples'] >= 1 and entry['cost_ratio'] > 0
        assert len(entry['curves']['iteration']) >= 1
    assert runs['pi2']['samples'] == 20
    # MO-IRL's cost is usable by its last iteration; PI2-IRL's one fit is not (ratio 1.37).
    assert 0 < runs['mo']['usable_time_s'] <= runs['mo']['wall_time_s']
    assert 1 <= runs['mo']['usable_iteration'] <= runs['mo']['iterations']
    assert runs['pi2']['usable_time_s'] is None and runs['pi2']['usable_iteration'] is None
    md = (out / 'report.md').read_text()
    assert '| pm1 |' in md and '0.5085' in md and 'paper PI2-IRL' in md
    usable = md.split('## Time to a usable cost (s)')[1].split('## Per run')[0]
    assert f'| pm1 | {runs["mo"]["usable_time_s"]:.2f} ({runs["mo"]["usable_iteration"]}) |' \
        in usable and usable.rstrip().endswith('| never |')
    assert 'joint limits' not in md.split('## Cost under')[0]     # no Kuka task ran
    png = out / 'iterations_pm1.png'
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert data['figures']['iterations_pm1'] == 'iterations_pm1.png'


def test_reproduce_rejects_an_unknown_algorithm(tmp_path, capsys):
    rc = cli.main(['reproduce', '--tasks', 'pm1', '--algorithms', 'nope',
                   '--out', str(tmp_path)])
    assert rc == 2
    assert 'unknown algorithm' in capsys.readouterr().err


def test_reproduce_kuka_renders_the_rollouts_with_a_legend(tmp_path):
    out = tmp_path / 'rep'
    assert cli.main(['reproduce', '--tasks', 'kuka', '--algorithms', 'mo', '--out', str(out),
                     '--rollouts', '0']) == 0
    data = json.loads((out / 'report.json').read_text())
    assert data['tasks']['kuka']['mo']['joint_limit_violation'] == 0
    assert '| kuka | MO-IRL |' in (out / 'report.md').read_text()
    assert '| outside the joint limits [rad] |' in (out / 'report.md').read_text()
    assert "The Kuka problem keeps the joint limits; the paper's has none." in (
        out / 'report.md').read_text()
    assert data['figures']['render_kuka'] == 'render_kuka.png'
    assert data['render_legend']['kuka'] == 'MO-IRL red, demonstration blue'
    from PIL import Image
    img = np.asarray(Image.open(out / 'render_kuka.png').convert('RGB')).astype(float)
    assert img.shape[1] == 800 and img.std() > 5.0
    # The legend's swatches are drawn in the paths' own colours (red, then blue).
    for colour in PATH_COLOURS[:2]:
        target = 255 * np.array(colour[:3])
        assert (np.abs(img - target).max(axis=2) < 30).sum() > 50, colour


def test_reproduce_without_the_joint_limits_is_the_papers_problem(tmp_path):
    out = tmp_path / 'rep'
    assert cli.main(['reproduce', '--tasks', 'kuka', '--algorithms', 'mo', '--out', str(out),
                     '--rollouts', '0', '--no-render', '--no-joint-limits']) == 0
    data = json.loads((out / 'report.json').read_text())
    assert data['joint_limits'] is False
    assert data['tasks']['kuka']['mo']['joint_limit_violation'] > 0.2
    md = (out / 'report.md').read_text()
    assert "The Kuka problem is the paper's, without joint limits." in md
    assert ('`moirl learn TASK --algorithm A` (the Kuka tasks with `--no-joint-limits`)'
            in md)


def test_reproduce_refuses_no_joint_limits_without_a_kuka_task(tmp_path, capsys):
    assert cli.main(['reproduce', '--tasks', 'pm1', '--no-joint-limits',
                     '--out', str(tmp_path)]) == 2
    assert "no joint limits to leave out: none of ['pm1'] has a robot" in capsys.readouterr().err
