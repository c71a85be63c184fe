"""The launch files of launch/: installed, and checked with ROS's own launch and launch_ros.

launch and launch_ros are not on PyPI (launch_ros also needs composition_interfaces), so a
plain ``make test`` checks that setup.py installs every file of launch/ to
share/moirl_ros/launch and that package.xml depends on both. Where they import (a ROS
install, or PYTHONPATH set to them), every file is also loaded with launch's own loader, its
arguments and substitutions resolved in a LaunchContext and every Node checked: an
executable of this package, a parameter the node declares, a params file that exists; and
teaching_loop.launch.py is launched for real (ros2launch's launch_a_launch_file, what
``ros2 launch`` runs) until its four nodes are in the ROS graph, then stopped with Ctrl-C.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from pathlib import Path
import signal
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest
from ros_helpers import DISCOVERY_TIMEOUT_S, wait_for
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / 'launch').glob('*.launch.py'))
BIN = Path(sys.executable).parent
#: The nodes each file starts: node name -> executable.
NODES = {
    'learning.launch.py': {'demo_recorder': 'demo_recorder', 'irl_node': 'irl_node'},
    'expert_demo.launch.py': {'sim_node': 'sim_node', 'expert_mpc': 'mpc_node'},
    'learner_demo.launch.py': {'sim_node': 'sim_node', 'learner_mpc': 'mpc_node'},
    'teaching_loop.launch.py': {'demo_recorder': 'demo_recorder', 'irl_node': 'irl_node',
                                'sim_node': 'sim_node', 'expert_mpc': 'mpc_node'},
    'teach.launch.py': {'sim_node': 'sim_node', 'hand_guide': 'hand_guide',
                        'demo_recorder': 'demo_recorder', 'irl_node': 'irl_node',
                        'mpc_node': 'mpc_node', 'teach_ui': 'teach_ui'},
}
HAVE_LAUNCH = all(importlib.util.find_spec(name) is not None
                  for name in ('launch', 'launch_ros', 'composition_interfaces'))
needs_launch = pytest.mark.skipif(
    not HAVE_LAUNCH, reason='launch / launch_ros / composition_interfaces not installed (not '
    'on PyPI): only the install and the dependencies are checked')


def declared_parameters(executable: str) -> set[str]:
    """Return the names of the parameters the node of ``executable`` declares."""
    if executable == 'sim_node':
        from sim_bridge.sim_node import PARAMETERS
    elif executable == 'demo_recorder':
        from moirl_ros.nodes.demo_recorder import PARAMETERS
    elif executable == 'mpc_node':
        from moirl_ros.nodes.mpc_node import PARAMETERS
    elif executable == 'hand_guide':
        from moirl_ros.nodes.hand_guide import PARAMETERS
    elif executable == 'teach_ui':
        from moirl_ros.nodes.teach_ui import PARAMETERS
    else:
        from moirl_ros.core.irl.moirl import MoIrlOptions
        from moirl_ros.nodes.irl_node import PARAMETERS, TASK_PARAMETER
        return ({*PARAMETERS, *TASK_PARAMETER}
                | {f'moirl.{f.name}' for f in dataclasses.fields(MoIrlOptions)})
    return set(PARAMETERS)


def params_file_names(path: str) -> set[str]:
    """Return the (dotted) parameter names a ``/**`` params file sets."""
    def flatten(values: dict, prefix: str = '') -> set[str]:
        names = set()
        for key, value in values.items():
            names |= (flatten(value, f'{prefix}{key}.') if isinstance(value, dict)
                      else {prefix + key})
        return names
    (entry,) = yaml.safe_load(Path(path).read_text()).values()
    return flatten(entry['ros__parameters'])


def test_setup_installs_every_launch_file_and_package_xml_depends_on_launch():
    from distutils.core import run_setup  # setuptools' copy

    assert [f.name for f in LAUNCH_FILES] == sorted(NODES)
    here = os.getcwd()
    try:
        os.chdir(ROOT)
        dist = run_setup(str(ROOT / 'setup.py'), stop_after='init')
    finally:
        os.chdir(here)
    installed = dict(dist.data_files)
    assert sorted(installed['share/moirl_ros/launch']) == \
        [f'launch/{f.name}' for f in LAUNCH_FILES]
    assert 'config/sim_node.yaml' in installed['share/moirl_ros/config']
    depends = {e.text for e in ElementTree.parse(ROOT / 'package.xml').getroot()
               if e.tag in ('exec_depend', 'depend')}
    assert {'launch', 'launch_ros'} <= depends


@pytest.fixture
def ament_prefix(tmp_path, monkeypatch):
    """Return an ament prefix laid out as an install of moirl_ros, first on AMENT_PREFIX_PATH.

    share/moirl_ros/{launch,config} are this checkout's; lib/moirl_ros/ has the console
    scripts of the venv, as the install space does.
    """
    share = tmp_path / 'share'
    (share / 'ament_index' / 'resource_index' / 'packages').mkdir(parents=True)
    (share / 'ament_index' / 'resource_index' / 'packages' / 'moirl_ros').touch()
    (share / 'moirl_ros').mkdir()
    for name in ('launch', 'config', 'package.xml'):
        (share / 'moirl_ros' / name).symlink_to(ROOT / name)
    lib = tmp_path / 'lib' / 'moirl_ros'
    lib.mkdir(parents=True)
    for exe in ('sim_node', 'demo_recorder', 'irl_node', 'mpc_node'):
        (lib / exe).symlink_to(BIN / exe)
    monkeypatch.setenv('AMENT_PREFIX_PATH',
                       os.pathsep.join([str(tmp_path), os.environ.get('AMENT_PREFIX_PATH', '')]))
    return tmp_path


def resolved_nodes(path: Path, arguments: dict[str, str]) -> list:
    """Load a launch file with launch's loader and resolve it in a LaunchContext.

    Returns:
        The launch_ros Node actions, their substitutions performed (includes followed), and
        the context.
    """
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
    from launch.launch_description_sources import (
        get_launch_description_from_python_launch_file)
    from launch_ros.actions import Node

    description = get_launch_description_from_python_launch_file(str(path))
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    nodes = []

    def visit(entities) -> None:
        for entity in entities:
            if isinstance(entity, Node):
                entity._perform_substitutions(context)   # what Node.execute does first
                nodes.append(entity)
            elif isinstance(entity, (DeclareLaunchArgument, IncludeLaunchDescription)):
                visit(entity.visit(context) or ())
            else:
                visit(entity.describe_sub_entities())

    visit(description.entities)
    return nodes, context


@needs_launch
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_resolves_to_this_packages_nodes(path, ament_prefix):
    from launch.utilities import perform_substitutions

    nodes, context = resolved_nodes(path, {'expert_weights_file': '/tmp/expert_weights.yaml'})
    # node_name is the full name (no namespace given: a placeholder); the executable is a
    # console script of this package.
    got = {node.node_name.rsplit('/', 1)[-1]: Path(node.node_executable) for node in nodes}
    assert {name: exe.name for name, exe in got.items()} == NODES[path.name]
    for node in nodes:
        # The command's first word: ExecutableInPackage, found as ros2 run finds it.
        exe = Path(perform_substitutions(context, node.cmd[0]))
        assert exe.parent == ament_prefix / 'lib' / 'moirl_ros' and os.access(exe, os.X_OK)
        declared = declared_parameters(exe.name)
        # Each params file, and each dict of parameters as launch_ros writes it to a file.
        for value, is_file in node._Node__expanded_parameter_arguments:
            assert is_file and Path(value).is_file(), value
            names = params_file_names(value)
            assert not names - declared, (node.node_name, value, names - declared)
            (entry,) = yaml.safe_load(Path(value).read_text()).values()
            scene = entry['ros__parameters'].get('scene_file')
            if scene:   # relative: in the cwd, else in share/moirl_ros (sim_node)
                assert Path(scene).is_absolute() or (ROOT / scene).is_file(), scene
                assert (ament_prefix / 'share' / 'moirl_ros' / scene).is_file(), scene
        assert not node.expanded_remapping_rules


@needs_launch
def test_teaching_loop_starts_its_four_nodes_with_ros2_launch(tmp_path, ament_prefix):
    """teaching_loop.launch.py run as ``ros2 launch`` runs it: every node comes up."""
    import rclpy

    from moirl_ros.core.tasks import get_task
    from moirl_ros.core.weights import save_weights_file

    weights = tmp_path / 'expert_weights.yaml'
    task = get_task('kuka')
    save_weights_file(weights, task.feature_names, task.expert_weights)
    log = tmp_path / 'launch.log'
    # The venv's Python puts the colcon install space first on AMENT_PREFIX_PATH at start
    # (tools/link_workspace.py): put the fixture's prefix before it again.
    code = ('import os, sys; from ros2launch.api import launch_a_launch_file; '
            'os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.argv[1], '
            'os.environ["AMENT_PREFIX_PATH"]]); '
            'sys.exit(launch_a_launch_file(launch_file_path=sys.argv[2], '
            'launch_file_arguments=sys.argv[3:], noninteractive=True))')
    argv = [sys.executable, '-c', code, str(ament_prefix),
            str(ament_prefix / 'share' / 'moirl_ros' / 'launch' / 'teaching_loop.launch.py'),
            f'expert_weights_file:={weights}', f'state_dir:={tmp_path / "irl_state"}']
    env = {**os.environ, 'PATH': f'{BIN}{os.pathsep}{os.environ["PATH"]}'}
    with open(log, 'w') as out:
        launch = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)
    rclpy.init()
    node = rclpy.create_node('launch_test')
    try:
        def all_up() -> bool:
            assert launch.poll() is None, log.read_text()
            rclpy.spin_once(node, timeout_sec=0.05)
            return set(NODES['teaching_loop.launch.py']) <= set(node.get_node_names())

        wait_for(all_up, timeout=DISCOVERY_TIMEOUT_S + 60, what='the four nodes')
        wait_for(lambda: 'holding the goal' in log.read_text() or launch.poll() is not None,
                 timeout=60, what='the expert to reach the goal')
        assert launch.poll() is None, log.read_text()
    finally:
        node.destroy_node()
        rclpy.shutdown()
        launch.send_signal(signal.SIGINT)
        try:
            launch.wait(timeout=30)
        except subprocess.TimeoutExpired:
            launch.kill()
            launch.wait()
    text = log.read_text()
    print(text[-3000:])
    assert launch.returncode == 0, text
    assert 'process has died' not in text, text
