"""config/<node>.yaml of each node lists every parameter the node declares, at its default.

The files are what README and the node docs point to for ``--params-file``;
test_readme_tables.py starts the real nodes with them.
"""

import os

import pytest
import yaml

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config')


def _flatten(params: dict, prefix: str = '') -> dict:
    """Flatten nested keys as ROS reads them: {'moirl': {'w0': 1}} -> {'moirl.w0': 1}."""
    out = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


def declared_defaults(node: str) -> dict:
    if node == 'sim_node':
        from sim_bridge.sim_node import PARAMETERS
    elif node == 'demo_recorder':
        from moirl_ros.nodes.demo_recorder import PARAMETERS
    elif node == 'mpc_node':
        from moirl_ros.nodes.mpc_node import PARAMETERS
    else:
        from moirl_ros.core.tasks import get_task
        from moirl_ros.nodes.irl_node import PARAMETERS, TASK_PARAMETER, option_parameters
        return {**{n: d for n, (d, _) in {**TASK_PARAMETER, **PARAMETERS}.items()},
                **option_parameters(get_task('kuka').irl_options())}
    return {name: default for name, (default, _) in PARAMETERS.items()}


@pytest.mark.parametrize('node', ['sim_node', 'demo_recorder', 'irl_node', 'mpc_node'])
def test_params_file_lists_every_parameter_at_its_default(node):
    with open(os.path.join(CONFIG, f'{node}.yaml')) as stream:
        # Keyed /** (every node name), so a renamed node (-r __node:=...) takes it too.
        params = _flatten(yaml.safe_load(stream)['/**']['ros__parameters'])
    # A default of None (unset) is a commented-out example in the file.
    expected = {n: v for n, v in declared_defaults(node).items() if v is not None}
    assert params == expected
    for name, value in params.items():   # same types too: 100.0, not 100
        assert type(value) is type(expected[name]), (name, value)


def test_a_renamed_node_takes_its_params_file(tmp_path):
    """The files are keyed /**: mpc_node run as expert_mpc (README's by-hand loop) reads them.

    A copy with a bad rate_hz proves it: the renamed node refuses it.
    """
    import subprocess
    import sys
    text = open(os.path.join(CONFIG, 'mpc_node.yaml')).read()
    assert '    rate_hz: 100.0' in text
    params = tmp_path / 'mpc.yaml'
    params.write_text(text.replace('    rate_hz: 100.0', '    rate_hz: -1.0'))
    done = subprocess.run([os.path.join(os.path.dirname(sys.executable), 'mpc_node'),
                           '--ros-args', '-r', '__node:=expert_mpc', '--params-file',
                           str(params)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert 'parameter rate_hz must be finite and > 0, got -1.0' in done.stderr, done.stderr
