"""The paper's Fig. 3 panels in `moirl reproduce`: their definitions, a run, the ordering."""

import json

from moirl_ros import cli
from moirl_ros.core.irl.moirl import FIG3_ORDER, FIG3_PANELS, MoIrlOptions
from moirl_ros.core.tasks import get_task


def test_panels_are_the_papers_definitions():
    base = get_task('pm2').irl_options()
    assert base.n_subsets > 1 and base.l2 > 0 and base.step_acceptance
    opts = {p: base.ablation(a) for p, (a, _) in FIG3_PANELS.items()}

    def parts(o):
        return (o.n_subsets > 1, o.step_acceptance, o.l1 > 0 or o.l2 > 0)
    # (subsampling, step acceptance, regularisation) of each panel, as the caption says.
    assert parts(opts['a']) == (False, False, False)
    assert parts(opts['b']) == (True, False, False)
    assert parts(opts['c']) == (True, True, False)
    assert parts(opts['d']) == (True, False, True)
    assert parts(opts['e']) == (True, True, True)
    assert opts['e'] == base
    assert sorted(FIG3_ORDER) == [('b', 'a'), ('c', 'b'), ('d', 'b'), ('e', 'c'), ('e', 'd')]
    assert MoIrlOptions.paper().ablation('subsampling_only').n_subsets == 20


def test_reproduce_prints_and_writes_the_panels_and_their_ordering(tmp_path, capsys):
    out = tmp_path / 'rep'
    assert cli.main(['reproduce', '--tasks', 'pm2', '--algorithms', 'mo', '--out', str(out),
                     '--rollouts', '0', '--no-render', '--fig3-experts', '1']) == 0
    text = capsys.readouterr().out
    for panel in 'abcde':
        assert f'[fig3 {panel}] ' in text
    assert '[fig3] paper ordering: b >= a ' in text
    data = json.loads((out / 'report.json').read_text())
    f3 = data['fig3']
    assert list(f3['panels']) == list('abcde') and f3['experts'] == 1
    assert {p['ablation'] for p in f3['panels'].values()} == {
        'none', 'subsampling_only', 'no_regularization', 'no_step_acceptance', 'full'}
    assert f3['order_holds'] == all(o['holds'] for o in f3['order'])
    md = (out / 'report.md').read_text()
    assert '## Fig. 3: the ablation panels on PM2' in md and "The paper's ordering" in md
