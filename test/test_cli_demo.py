"""`moirl demo` argument handling (the teaching loop itself is `make demo`)."""

import pytest

from moirl_ros import cli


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
