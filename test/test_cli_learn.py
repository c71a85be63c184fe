"""`moirl learn`: output, --json keys, --png, --scene, errors; config YAML = built-in scenes."""

import json
import os
import re

from moirl_ros import cli
from moirl_ros.core.errors import InvalidSceneError
from moirl_ros.core.tasks.pointmass import builtin_scene, PointMassScene
import pytest
import yaml

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config')
KEYS = {'task', 'iterations', 'oc_solves', 'wall_time_s', 'cost_ratio', 'feature_distance',
        'goal_distance', 'collisions', 'generalization_success_rate', 'weights',
        'guided_cost_ratio', 'guided_collisions', 'joint_limit_violation', 'robot',
        'demonstration_goal_distance'}


def test_learn_pm1_json_png_and_table(tmp_path, capsys):
    out_json, out_png = tmp_path / 'pm1.json', tmp_path / 'pm1.png'
    assert cli.main(['learn', 'pm1', '--json', str(out_json), '--png', str(out_png),
                     '--seed', '1']) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith('iter   1')
    for label in ('iterations', 'OC solves', 'cost ratio', 'feature distance', 'collisions',
                  'generalisation:'):
        assert label in text
    data = json.loads(out_json.read_text())
    assert KEYS <= set(data)
    assert data['task'] == 'pm1' and data['collisions'] == 0
    # The point mass has no joints: no limits to report.
    assert data['joint_limit_violation'] is None and data['joint_limit_scale'] is None
    assert data['robot'] is None
    assert 'joint limits' not in text
    assert data['demonstration_goal_distance'] < 0.5 and 'note: the demonstration' not in text
    assert data['cost_ratio'] <= 1.02
    assert set(data['weights']) == set(builtin_scene('pm1').feature_names())
    assert 0.0 <= data['generalization_success_rate'] <= 1.0
    assert out_png.read_bytes()[:4] == b'\x89PNG'
    # The weights table puts the hidden expert's normalised weights beside the learned ones.
    lines = text.splitlines()
    header = lines.index('weights normalised by their maximum:') + 1
    assert lines[header].split() == ['feature', 'learned', 'expert']
    rows = {ln.split()[0]: ln.split()[1:] for ln in lines[header + 1:header + 1 + len(KEYS)]}
    expert = builtin_scene('pm1').expert_weights         # {'running/goal': ..., ...}
    assert float(rows['running/obstacle_0'][1]) == pytest.approx(
        expert['running/obstacle_0'] / max(expert.values()), rel=1e-3)
    assert float(rows['running/goal'][0]) == pytest.approx(
        data['normalized_weights']['running/goal'], rel=1e-3)


def test_json_dash_writes_the_json_alone_to_stdout_and_the_report_to_stderr(
        tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)          # a file named '-' would land here
    assert cli.main(['learn', 'pm1', '--rollouts', '0', '--json', '-']) == 0
    out, err = capsys.readouterr()
    data = json.loads(out)
    assert KEYS <= set(data) and data['task'] == 'pm1'
    assert err.splitlines()[0].startswith('iter   1') and 'cost ratio' in err
    assert 'wrote' not in err and not (tmp_path / '-').exists()


def test_a_scene_whose_own_demonstration_misses_the_goal_is_pointed_out(tmp_path, capsys):
    # A legal but odd time step: 100 knots of 1 ns, no time to move.
    data = yaml.safe_load(open(os.path.join(CONFIG, 'kuka.yaml')))
    data['dt'] = 1e-9
    scene = tmp_path / 'instant.yaml'
    scene.write_text(yaml.safe_dump(data))
    assert cli.main(['learn', 'kuka', '--scene', str(scene), '--rollouts', '0']) == 0
    text = capsys.readouterr().out
    assert re.search(r'note: the demonstration itself ends 0\.\d+ m from the goal \(tolerance '
                     r"0\.02 m\); is the goal reachable in the task's 1e-07 s\?", text), text


def test_learn_without_rollouts_prints_no_generalisation_line(capsys):
    assert cli.main(['learn', 'pm1', '--rollouts', '0']) == 0
    assert 'generalisation' not in capsys.readouterr().out


def test_learn_with_a_scene_file(tmp_path, capsys):
    data = yaml.safe_load(open(os.path.join(CONFIG, 'pm1.yaml')))
    data['obstacles'][0]['centre'] = [5.0, 5.3]
    scene = tmp_path / 'scene.yaml'
    scene.write_text(yaml.safe_dump(data))
    out_json = tmp_path / 'out.json'
    assert cli.main(['learn', 'pm1', '--scene', str(scene), '--json', str(out_json),
                     '--rollouts', '0']) == 0
    assert json.loads(out_json.read_text())['collisions'] == 0


@pytest.mark.parametrize('change, words', [
    (lambda d: d.pop('goal'), 'missing'),
    (lambda d: d['obstacles'][0].__setitem__('radius', -1), 'radius must be positive'),
    (lambda d: d.__setitem__('start', [5.0, 4.8]), 'inside obstacle 0'),
    (lambda d: d['expert_weights']['running'].__setitem__('ureg', -2), 'must be >= 0'),
    (lambda d: d.__setitem__('colour', 'red'), 'unknown scene keys'),
    (lambda d: d.__setitem__('goal', [10.0, 5.0, 0.0]), 'goal must be 2 finite numbers'),
    (lambda d: d.__setitem__('dt', 'fast'), 'dt is not a number'),
    (lambda d: d.__setitem__('duration', 1.0e6),
     r'duration 1e\+06 s at dt 0.05 s gives 20000000 knots; at most 10000 are allowed'),
    (lambda d: d.__setitem__('rollout_box', [2.0, -1.0, 1.0, 9.0]),
     r'rollout_box must be \[xmin, xmax, ymin, ymax\] with xmin < xmax'),
    (lambda d: d.__setitem__('mass', True), 'mass is not a number: True'),
    (lambda d: d.__setitem__('goal', [True, 5.0]), r'goal is not numeric: \[True, 5.0\]'),
    (lambda d: d.__setitem__('name', [1, 2]), r'name must be a string, got \[1, 2\]'),
])
def test_bad_scenes_raise_and_exit_2(tmp_path, capsys, change, words):
    data = yaml.safe_load(open(os.path.join(CONFIG, 'pm1.yaml')))
    change(data)
    with pytest.raises(InvalidSceneError, match=words):
        PointMassScene.from_dict(data)
    scene = tmp_path / 'bad.yaml'
    scene.write_text(yaml.safe_dump(data))
    assert cli.main(['learn', 'pm1', '--scene', str(scene)]) == 2
    assert words.split()[0] in capsys.readouterr().err


@pytest.mark.parametrize('name', ['pm1', 'pm2', 'pm3'])
def test_config_files_are_the_builtin_scenes(name):
    assert PointMassScene.from_yaml(os.path.join(CONFIG, f'{name}.yaml')) == builtin_scene(name)


def test_unknown_task_exits_2(capsys):
    assert cli.main(['learn', 'pm9']) == 2
    assert 'unknown task' in capsys.readouterr().err


def test_output_paths_are_checked_before_learning(tmp_path, capsys):
    for option, path, words in (
            ('--json', tmp_path / 'missing' / 'x.json', 'does not exist'),
            ('--json', tmp_path, 'is a directory'),
            ('--png', tmp_path / 'missing' / 'x.png', 'does not exist'),
            ('--png', tmp_path / 'x.txt', 'must end in one of .png')):
        assert cli.main(['learn', 'pm1', option, str(path)]) == 2
        out = capsys.readouterr()
        assert f'moirl learn: error: {option} ' in out.err and words in out.err, out.err
        assert 'iter' not in out.out                   # refused before any iteration
    assert not (tmp_path / 'x.txt').exists()


@pytest.mark.parametrize('argv, words', [
    (['pm1', '--seed', '-1'], 'argument --seed: must be >= 0, got -1'),
    (['pm1', '--rollouts', '-3'], 'argument --rollouts: must be >= 0, got -3'),
    (['pm1', '--rollouts', 'many'], "argument --rollouts: 'many' is not an integer"),
])
def test_bad_numbers_are_refused_by_argparse(capsys, argv, words):
    with pytest.raises(SystemExit) as exit_:
        cli.main(['learn', *argv])
    assert exit_.value.code == 2 and words in capsys.readouterr().err


def test_bag_learning_refuses_a_baseline_and_a_point_mass_task(tmp_path, capsys):
    bag = tmp_path / 'no_bag'      # refused before the bag is opened
    assert cli.main(['learn', '--bag', str(bag), '--algorithm', 'is']) == 2
    assert '--bag learns with MO-IRL, as irl_node does' in capsys.readouterr().err
    assert cli.main(['learn', 'pm1', '--bag', str(bag)]) == 2
    assert ("task 'pm1' is a point-mass task with no robot: scenes and demonstrations from "
            'messages need an arm task (kuka, kuka_changed)') in capsys.readouterr().err


def test_json_has_null_where_a_figure_is_not_a_number(tmp_path):
    from moirl_ros.output import dumps_json, write_json
    path = tmp_path / 'x.json'
    write_json(path, {'cost_ratio': float('nan'), 'rows': [1.5, float('inf')], 'n': 2})
    assert json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(c)) == {
        'cost_ratio': None, 'rows': [1.5, None], 'n': 2}
    assert 'NaN' not in dumps_json({'a': [float('-inf')]})


def test_kuka_with_and_without_joint_limits(tmp_path, capsys):
    """The default problem keeps the learned rollout within the joint limits.

    The paper's, without them (--no-joint-limits), leaves one.
    """
    limited, free = tmp_path / 'limited.json', tmp_path / 'free.json'
    assert cli.main(['learn', 'kuka', '--rollouts', '0', '--json', str(limited)]) == 0
    assert re.search(r'outside the joint limits by \[rad\] +0\.000\n', capsys.readouterr().out)
    assert cli.main(['learn', 'kuka', '--rollouts', '2', '--no-joint-limits',
                     '--json', str(free)]) == 0
    text = capsys.readouterr().out
    limited, free = json.loads(limited.read_text()), json.loads(free.read_text())
    assert limited['joint_limit_violation'] == 0 and limited['joint_limit_scale'] == 10.0
    assert limited['robot'] == free['robot'] == 'iiwa14'
    assert free['joint_limit_violation'] > 0.2 and free['joint_limit_scale'] is None
    # The other starts' rollouts: success needs the limits too, and each row says by how much.
    assert 'reach the goal without collision, within the joint limits' in text
    rows = [line for line in text.splitlines() if line.startswith('  start (')]
    assert len(rows) == 2 and all('outside the limits' in row for row in rows), rows


def test_no_joint_limits_is_refused_where_it_means_nothing(tmp_path, capsys):
    assert cli.main(['learn', 'pm1', '--no-joint-limits']) == 2
    assert "task 'pm1' has no joint limits to leave out" in capsys.readouterr().err
    assert cli.main(['learn', '--bag', str(tmp_path / 'no_bag'), '--no-joint-limits']) == 2
    assert '--bag learns with the problem irl_node solves' in capsys.readouterr().err


@pytest.mark.skipif(not os.path.exists('/dev/full'), reason='needs /dev/full')
def test_an_output_that_fails_while_written_is_named_not_a_traceback(capsys):
    """The check before learning passes /dev/full (a writable file); the write then fails."""
    assert cli.main(['learn', 'pm1', '--rollouts', '0', '--json', '/dev/full']) == 2
    captured = capsys.readouterr()
    assert "moirl learn: error: cannot write --json '/dev/full': No space left on device" in (
        captured.err), captured.err
    assert 'cost ratio' in captured.out  # the table was printed before
