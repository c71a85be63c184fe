"""`moirl demo` argument handling (the teaching loop itself is `make demo`)."""

import pathlib
import sys

from moirl_ros import cli, teaching_demo
import pytest


def test_options_reach_the_demo_and_bad_mpc_params_exit_2(capsys, tmp_path):
    # Options that come first reach the demo's own parser (argparse's REMAINDER used to drop
    # them: "unrecognized arguments: --no-bag").
    runs = tmp_path / 'runs'
    assert cli.main(['demo', '--no-bag', '--runs', str(runs), '--mpc-param', 'knots']) == 2
    err = capsys.readouterr().err
    assert "moirl demo: error: --mpc-param takes NAME:=VALUE, got 'knots'" in err, err
    # A name mpc_node does not have: refused before any node starts, with the near one.
    assert cli.main(['demo', '--runs', str(runs), '--mpc-param', 'knot:=40']) == 2
    err = capsys.readouterr().err
    assert ("moirl demo: error: --mpc-param knot:=40: mpc_node has no parameter 'knot' (did "
            'you mean knots?)') in err, err
    assert not runs.exists()


def test_a_scene_the_demo_cannot_run_exits_2_before_anything_starts(capsys, tmp_path):
    """A missing scene, or an arm sim_node cannot simulate: one line, exit 2, no run dir."""
    runs = tmp_path / 'runs'
    kuka = (pathlib.Path(__file__).resolve().parent.parent / 'config' / 'kuka.yaml')
    panda = tmp_path / 'panda.yaml'
    panda.write_text('\n'.join(
        'robot: panda' if line.startswith('robot:') else line
        for line in kuka.read_text().splitlines() if not line.startswith('start:')))
    cases = [(tmp_path / 'missing.yaml', 'cannot read scene'),
             (panda, "robot 'panda' has no MuJoCo model in moirl_ros: only iiwa14 can be "
                     'simulated')]
    for scene, words in cases:
        assert cli.main(['demo', '--runs', str(runs), '--scene', str(scene)]) == 2
        err = capsys.readouterr().err
        assert err.startswith('moirl demo: error: ') and words in err, err
        assert 'Traceback' not in err
    assert not runs.exists()


def test_a_node_refusing_its_parameter_fails_the_demo_with_its_words(tmp_path):
    """A value the expert refuses (knots:=abc) ends the demo with the node's words.

    It passes the demo's name check; the demo quotes the node's line, exits 2, and
    runs/latest stays where the last good run left it.
    """
    import subprocess
    runs = tmp_path / 'runs'
    done = subprocess.run(
        [sys.executable, '-m', 'moirl_ros.cli', 'demo', '--runs', str(runs), '--no-bag',
         '--dds-shared-memory', '--mpc-param', 'knots:=abc'],
        capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert ('moirl demo: expert exited with code 2: mpc_node: invalid parameters: parameter '
            "knots must be an integer, got 'abc'; see ") in done.stderr, done.stderr
    assert not (runs / 'latest').exists()
    (failed,) = list(runs.iterdir())
    assert (failed / 'logs' / 'expert.log').exists()     # its logs stay


def test_demo_help_lists_its_options(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(['demo', '--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert '--mpc-param' in out and '--execute-s' in out


def test_a_logged_rejection_ends_the_wait_for_what_it_rules_out(tmp_path):
    """A take the recorder rejects (a busy machine slowed the expert) ends the demo at once.

    The demo names the line, instead of ending after the 45 s wait for a demonstration that
    cannot come.
    """
    processes = teaching_demo.Processes(tmp_path)
    line = '[ERROR] [demo_recorder]: demonstration rejected, 1313 samples over 5.250 s: slow'
    proc = processes.start('recorder', pathlib.Path(sys.executable).name, '-c',
                           f'print({line!r}, flush=True)')
    proc.wait(timeout=30)
    processes.running.clear()     # exited on purpose: only its log matters here
    processes.check_logs((('irl', 'rejected:'),), what='a demonstration')   # no irl log yet
    with pytest.raises(teaching_demo.DemoError) as exc:
        processes.check_logs(teaching_demo.TAKE_REJECTED, what='a demonstration')
    assert str(exc.value).startswith(f'while waiting for a demonstration, recorder logged: '
                                     f'{line} (so the take will not be learned from; '
                                     f'see {tmp_path / "recorder.log"}')
