"""`moirl demo` argument handling (the teaching loop itself is `make demo`)."""

import pathlib
import sys

from moirl_ros import cli, teaching_demo
import pytest


def test_options_reach_the_demo_and_bad_mpc_params_exit_2(capsys):
    # Options that come first reach the demo's own parser (argparse's REMAINDER used to drop
    # them: "unrecognized arguments: --no-bag").
    with pytest.raises(SystemExit) as exc:
        cli.main(['demo', '--no-bag', '--mpc-param', 'knots'])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert '--mpc-param takes NAME:=VALUE' in err and "'knots'" in err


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
