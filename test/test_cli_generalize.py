"""`moirl generalize` on a tiny instance, its bad arguments, and `moirl learn --method paper`."""

import json

from moirl_ros import cli
from moirl_ros import generalize
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.irl.moirl import MoIrlOptions
from moirl_ros.core.tasks import get_task
import pytest


def test_generalize_point_mass_tiny_table_and_json(tmp_path, capsys):
    out = tmp_path / 'g.json'
    assert cli.main(['generalize', '--task', 'pm', '--train', '2', '--test', '2', '--demos', '2',
                     '--seed', '1', '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'pm: mo (default), 2 take(s) in 2 train scene(s), 1 expert weighting(s)' in text
    data = json.loads(out.read_text())
    s = data['summary']
    assert s['tests'] == 2 == len(data['scores'])
    assert 0 <= s['usable'] <= 2 and s['usable_rate'] == s['usable'] / 2
    assert s['median_learn_s'] > 0 and s['scenes_drawn'] >= 4
    assert {sc['scene'] for sc in data['scores']} == {'e0_test_0', 'e0_test_1'}
    # The same seed, the same scenes and the same learned cost.
    again = generalize.generalize('pm', n_train=2, n_test=2, n_demos=2, seed=1)
    assert [sc['cost_ratio'] for sc in again['scores']] == [
        sc['cost_ratio'] for sc in data['scores']]


def test_generalize_in_scene_with_a_baseline():
    data = generalize.generalize('pm', n_train=0, n_test=1, n_demos=1, in_scene=True,
                                 algorithm='pi2', seed=2)
    assert data['summary']['tests'] == 1 and data['in_scene']


@pytest.mark.parametrize('kwargs, match', [
    ({'n_train': 1, 'n_demos': 2}, r'demos must be in \[1, train scenes = 1\]'),
    ({'n_train': 1, 'n_demos': 1, 'algorithm': 'is'}, 'learns from one take: use in_scene'),
    ({'n_train': 1, 'n_demos': 1, 'in_scene': True}, 'demos 1 and train 0'),
    ({'n_train': 1, 'n_demos': 1, 'method': 'fast'}, "unknown method 'fast'"),
    ({'n_train': 1, 'n_demos': 1, 'n_test': 0}, 'test scenes and experts must be >= 1'),
])
def test_generalize_bad_arguments(kwargs, match):
    with pytest.raises(InvalidOptionsError, match=match):
        generalize.generalize('pm', **{'n_test': 1, **kwargs})


def test_generalize_unknown_task_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(['generalize', '--task', 'pm1'])
    assert info.value.code == 2
    assert "invalid choice: 'pm1'" in capsys.readouterr().err


def test_learn_method_paper_runs_the_papers_options(tmp_path, capsys, monkeypatch):
    from moirl_ros import api
    seen = []
    learn = api.learn

    def spy(*args, **kwargs):
        report = learn(*args, **kwargs)
        seen.append(kwargs.get('method'))
        return report
    monkeypatch.setattr(api, 'learn', spy)
    out = tmp_path / 'paper.json'
    assert cli.main(['learn', 'pm1', '--method', 'paper', '--rollouts', '0',
                     '--json', str(out)]) == 0
    assert seen == ['paper']
    assert json.loads(out.read_text())['task'] == 'pm1'
    assert get_task('pm1').irl_options('paper') == MoIrlOptions.paper()
    with pytest.raises(InvalidOptionsError, match="method 'paper' is a preset of MO-IRL"):
        api.learn('pm1', algorithm='pi2', method='paper')
    assert cli.main(['learn', 'pm1', '--method', 'paper', '--algorithm', 'is']) == 2
    assert '--method paper: a preset of MO-IRL' in capsys.readouterr().err
