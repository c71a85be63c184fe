"""ament_flake8 over the package's Python, as ``colcon test`` runs it on a ROS install.

The configuration is ament_flake8's own (google import order, single quotes, pep257
docstrings but for the summaries it leaves free, lines up to 99 characters). The paths are
named: the repository root also holds .venv, build/ and install/.
"""

from pathlib import Path

from ament_flake8.main import main_with_errors

ROOT = Path(__file__).resolve().parent.parent
PATHS = ('moirl_ros', 'sim_bridge', 'test', 'bench', 'tools', 'launch', 'setup.py')


def test_flake8():
    rc, errors = main_with_errors(argv=[str(ROOT / path) for path in PATHS])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)
