"""The colcon install space holds the four executables and both packages' ament index."""

import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL = ROOT / 'install'
NODES = ('sim_node', 'demo_recorder', 'irl_node', 'mpc_node')


def install_prefixes() -> dict[str, pathlib.Path]:
    if (INSTALL / 'share' / 'ament_index').is_dir():  # merged layout
        return {'moirl_ros': INSTALL, 'moirl_msgs': INSTALL}
    return {name: INSTALL / name for name in ('moirl_ros', 'moirl_msgs')}


def test_install_space_has_nodes_and_index():
    prefixes = install_prefixes()
    for node in NODES:
        exe = prefixes['moirl_ros'] / 'lib' / 'moirl_ros' / node
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    for package, prefix in prefixes.items():
        index = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
        assert (index / package).is_file()


@pytest.mark.parametrize('node', NODES)
def test_console_script_on_venv_path(node):
    exe = pathlib.Path(sys.executable).parent / node
    assert exe.is_file(), f'{exe} missing: pip install -e . did not run'
    result = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage' in (result.stdout + result.stderr).lower()
