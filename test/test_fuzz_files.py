"""Fuzz the file loaders: scene YAML (moirl, sim_node), weights files (mpc_node), params files.

Each case writes a file, structured (config/*.yaml with values replaced by any YAML value)
or as mutated bytes (flipped, cut, inserted YAML syntax, invalid UTF-8, anchors), and gives
it to the loader as the node or `moirl` does. The loader must return a valid value or raise
its named error naming the file's field, never another exception, never a hang
(fuzz_support). The cases tried per loader are printed and summed up at the end of the run.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import re
import signal

from fuzz_support import any_float, any_text, Cases, fuzz_settings
from hypothesis import example, given, strategies as st
from moirl_ros.core.errors import InvalidSceneError, InvalidWeightsError
from moirl_ros.core.tasks import get_task
from moirl_ros.core.tasks.pointmass import PointMassScene
from moirl_ros.core.weights import load_weights_file
import pytest
import yaml

CONFIG = Path(__file__).resolve().parent.parent / 'config'

# ------------------------------------------------------------------------------ YAML values
yaml_scalar = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(-10, 10), any_float, any_text,
    st.floats(0.01, 1.0), st.dates(), st.datetimes(), st.binary(max_size=8),
    st.sampled_from(['.nan', '1e400', 'yes', '~', '0x1F', 'inf', '-.inf', '2001-12-14']))
yaml_value = st.recursive(
    yaml_scalar, lambda inner: st.one_of(
        st.lists(inner, max_size=8),
        st.dictionaries(st.one_of(any_text, st.integers(-3, 3), st.booleans(), st.none()),
                        inner, max_size=5)),
    max_leaves=20)
#: A short list of numbers of about the right length, sometimes not.
number_list = st.one_of(st.lists(st.one_of(st.floats(-1.0, 1.0), yaml_scalar), min_size=2,
                                 max_size=8),
                        st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))


def at(data, path):
    """Return the container and key of ``path`` (keys and indices) in nested data."""
    for key in path[:-1]:
        data = data[key]
    return data, path[-1]


def paths(data, prefix=()):
    """Every path to a value of nested dicts and lists."""
    out = []
    items = data.items() if isinstance(data, dict) else enumerate(data) \
        if isinstance(data, list) else ()
    for key, value in items:
        out.append(prefix + (key,))
        out.extend(paths(value, prefix + (key,)))
    return out


@st.composite
def mutated(draw, base: dict, values=yaml_value) -> dict:
    """Return ``base`` (parsed YAML) with a few values replaced (``values``), removed, added."""
    data = yaml.safe_load(yaml.safe_dump(base))          # a deep copy
    for _ in range(draw(st.integers(1, 4))):
        where = paths(data)
        if not where:
            break
        container, key = at(data, draw(st.sampled_from(where)))
        action = draw(st.sampled_from(['replace', 'replace', 'numbers', 'delete', 'add']))
        if action == 'replace':
            container[key] = draw(values)
        elif action == 'numbers':
            container[key] = draw(number_list)
        elif action == 'delete':
            del container[key]
        elif isinstance(container, dict):
            container[draw(st.one_of(any_text, st.integers()))] = draw(values)
        else:
            container.append(draw(values))
    return data


#: Inserted into a file's bytes: YAML syntax, tags, anchors, control and invalid bytes.
FRAGMENTS = [b': ', b'- ', b'[', b']', b'{', b'}', b'&a ', b'*a', b'*b', b'!!binary ',
             b'!!python/object/apply:os.system ["true"]', b'!!float ', b'!!str ', b'\t',
             b'\x00', b'\xef\xbb\xbf', b'%YAML 1.1\n', b'---\n', b'...\n', b"'", b'"', b'\\',
             b'\n', b'  ', b'1e400', b'.nan', b'-.inf', b'0x7fffffff', b'~', b'\xc3\xa9',
             b'\xff\xfe', b'\xed\xa0\x80', b'? ', b'|\n', b'>\n', b'#', b'<<: *a\n', b',']


@st.composite
def mutated_bytes(draw, base: bytes) -> bytes:
    """Return ``base`` with bytes flipped, cut, inserted, or the file cut short."""
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 6))):
        action = draw(st.sampled_from(['flip', 'insert', 'insert', 'delete', 'truncate']))
        i = draw(st.integers(0, len(data)))
        if action == 'flip' and data:
            data[min(i, len(data) - 1)] = draw(st.integers(0, 255))
        elif action == 'insert':
            data[i:i] = draw(st.one_of(st.sampled_from(FRAGMENTS), st.binary(max_size=4)))
        elif action == 'delete':
            del data[i:i + draw(st.integers(1, 20))]
        else:
            del data[i:]
    return bytes(data)


def anchor_bomb(key: str, depth: int, *, fan_out: int = 9) -> str:
    """Return a YAML file whose ``key`` is ``fan_out ** depth`` numbers, ~40 bytes a level.

    The anchors share their lists (yaml.safe_load is quick); whatever walks or prints the
    value expands it.
    """
    value = '&a0 [' + ', '.join(['0.1'] * fan_out) + ']'
    for i in range(1, depth):
        value = f'&a{i} [{value}, ' + ', '.join([f'*a{i - 1}'] * (fan_out - 1)) + ']'
    return f'goal: [0.45, 0.35, 0.45]\n{key}: {value}\n'


def file_text(data) -> bytes:
    """YAML of a structure (any of hypothesis' YAML values), or bytes as they are."""
    if isinstance(data, bytes):
        return data
    return yaml.safe_dump(data, allow_unicode=True).encode('utf-8', 'surrogatepass')


def scene_files(config_name: str):
    """Scene files: a config file structured-mutated, byte-mutated, or any YAML value."""
    text = (CONFIG / config_name).read_bytes()
    base = yaml.safe_load(text)
    return st.one_of(mutated(base), mutated(base), mutated_bytes(text),
                     mutated_bytes(file_text(base)), yaml_value)


#: Cases per loader by default: a case writes, parses (PyYAML, pure Python) and checks a file,
#: about 11 ms (10,007 kuka cases: 114 s of CPU); MOIRL_FUZZ_EXAMPLES sets another number.
FILE_EXAMPLES = 500
SCENE_WORDS = ('scene', 'box', 'goal', 'start', 'robot', 'margin', 'horizon', 'dt', 'name',
               'obstacle', 'weight', 'key', 'duration', 'mass', 'rollout_box', 'centre',
               'radius', 'quaternion', 'rpy', 'position', 'size', 'half_extents', 'joint')


# ------------------------------------------------------------------------------ scene YAML
def test_fuzz_kuka_scene_yaml(request, tmp_path):
    """`moirl learn kuka --scene FILE` and `moirl demo --scene FILE`: get_task('kuka', scene=)."""
    cases = Cases('scene YAML: get_task(kuka, scene=FILE) (moirl learn / demo)', request,
                  expect=InvalidSceneError, words=SCENE_WORDS)
    path = tmp_path / 'scene.yaml'

    @fuzz_settings(FILE_EXAMPLES)
    @given(data=scene_files('kuka.yaml'))
    @example(data=(CONFIG / 'kuka.yaml').read_bytes())
    @example(data=anchor_bomb('start', 9).encode())             # was a hang (9 ** 9 numbers)
    @example(data=b'[' * 5000)                                    # was a RecursionError
    @example(data=b'start: !!float')                              # was an IndexError
    @example(data=b'start: 2001-02-30')                           # was a ValueError
    @example(data={'name': 'x', 1: 2, 'foo': 3})                 # was a TypeError (sorted)
    @example(data={'goal': [0.45, 0.35, 0.45], 'expert_weights': {'running': [1]}})  # TypeError
    def run(data):
        path.write_bytes(file_text(data))
        task, _ = cases.call(get_task, 'kuka', scene=str(path))
        if task is not None:
            assert task.scene.start.shape == (task.nq,) and task.scene.goal.shape == (3,)
            assert 2 <= task.scene.horizon and task.scene.dt > 0
    run()
    cases.report()


def test_fuzz_pointmass_scene_yaml(request, tmp_path):
    """`moirl learn pm1 --scene FILE`: PointMassScene.from_yaml."""
    cases = Cases('scene YAML: PointMassScene.from_yaml (moirl learn pm1)', request,
                  expect=InvalidSceneError, words=SCENE_WORDS)
    path = tmp_path / 'pm.yaml'

    @fuzz_settings(FILE_EXAMPLES)
    @given(data=scene_files('pm1.yaml'))
    @example(data=(CONFIG / 'pm1.yaml').read_bytes())
    @example(data=anchor_bomb('start', 9).encode())
    @example(data={'start': [0.0, 5.0], 'goal': [10.0, 5.0], 'duration': 1.5, 'obstacles': [],
                   'expert_weights': {'running': [0.0]}})          # was a TypeError
    def run(data):
        path.write_bytes(file_text(data))
        scene, _ = cases.call(PointMassScene.from_yaml, path)
        if scene is not None:
            assert scene.dt > 0 and scene.duration > 0 and len(scene.start) == 2
            assert all(math.isfinite(v) for v in scene.start + scene.goal)
    run()
    cases.report()


def sim_node_scene(path):
    """Do what sim_node does with its scene_file (before the simulation): load, check it."""
    from moirl_ros.conversions import scene_to_msg, task_from_scene_msg
    from moirl_ros.core.tasks.kuka import check_obstacles
    from moirl_ros.robots import load_robot
    from sim_bridge.scene import load_scene
    scene, ignored = load_scene(path)
    if scene.goal is not None:
        task_from_scene_msg(scene_to_msg(scene))
    else:
        check_obstacles(load_robot(scene.robot_name), scene.boxes, scene.start)
    return scene, ignored


def test_fuzz_sim_node_scene_yaml(request, tmp_path):
    """sim_node's scene_file: sim_bridge.scene.load_scene and the checks sim_node makes."""
    cases = Cases('scene YAML: sim_bridge load_scene + checks (sim_node)', request,
                  expect=InvalidSceneError, words=SCENE_WORDS)
    path = tmp_path / 'sim.yaml'

    @fuzz_settings(FILE_EXAMPLES)
    @given(data=scene_files('kuka.yaml'))
    @example(data=(CONFIG / 'kuka.yaml').read_bytes())
    @example(data=anchor_bomb('start', 9).encode())
    @example(data=anchor_bomb('boxes', 9).encode())
    @example(data=anchor_bomb('frame_id', 9).encode())           # was a hang (str of it)
    @example(data=anchor_bomb('robot', 9).encode())
    def run(data):
        path.write_bytes(file_text(data))
        got, _ = cases.call(sim_node_scene, path)
        if got is not None:
            scene, ignored = got
            assert scene.start.shape == (len(scene.joint_names),)
            assert all(isinstance(k, str) for k in ignored)
    run()
    cases.report()


# ------------------------------------------------------------------------------ weights file
def weights_files():
    base = {'running/goal': 0.01, 'running/xreg': 0.001, 'terminal/goal': 1.0}
    return st.one_of(mutated(base), mutated_bytes(file_text(base)), yaml_value,
                     st.dictionaries(any_text, yaml_value, max_size=6))


def test_fuzz_weights_file(request, tmp_path):
    """mpc_node's weights_file: load_weights_file."""
    cases = Cases('weights file: load_weights_file (mpc_node weights_file)', request,
                  expect=InvalidWeightsError, words=('weights file',))
    path = tmp_path / 'weights.yaml'

    @fuzz_settings(FILE_EXAMPLES)
    @given(data=weights_files())
    @example(data=b'running/goal: 1.0\n\xff\xfe')                # was a UnicodeDecodeError
    @example(data=anchor_bomb('running/goal', 9).encode())
    @example(data=b'[' * 5000)
    @example(data=b'!!float')                                     # was an IndexError
    def run(data):
        path.write_bytes(file_text(data))
        weights, _ = cases.call(load_weights_file, path)
        if weights is not None:
            assert weights and all(isinstance(k, str) for k in weights)
            assert all(math.isfinite(v) and v >= 0 for v in weights.values())
    run()
    cases.report()


# ------------------------------------------------------------------------------ params files
PARAMS_EXAMPLES = 100


class _StartOnly:
    """An executor that ends the node's spinning at once: the node has started."""

    def add_node(self, node) -> None:  # noqa: D102
        pass

    def spin_once(self, timeout_sec=None):  # noqa: D102, ARG002
        raise KeyboardInterrupt

    def shutdown(self, timeout_sec=None) -> None:  # noqa: D102, ARG002
        pass


def node_classes():
    from moirl_ros.nodes.demo_recorder import DemoRecorder
    from moirl_ros.nodes.irl_node import IrlNode
    from moirl_ros.nodes.mpc_node import MpcNode
    from sim_bridge.sim_node import SimNode
    return {'sim_node': SimNode, 'demo_recorder': DemoRecorder, 'irl_node': IrlNode,
            'mpc_node': MpcNode}


def start_node(node: str, node_class, path: Path, workdir: Path) -> int:
    """Start ``node`` with ``--params-file path`` as its main() does; 0 once it spins, or 2.

    run_node itself (its own signal handling, put back afterwards); the node does not spin.
    """
    from moirl_ros.nodes.runner import run_node
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    cwd = os.getcwd()
    os.chdir(workdir)         # a relative state_dir or bag_path lands in the test's directory
    try:
        return run_node(node_class, argparse.ArgumentParser(prog=node),
                        [node, '--ros-args', '--params-file', str(path)],
                        make_spin_executor=_StartOnly, teardown_timeout_s=120.0)
    finally:
        os.chdir(cwd)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


int64 = st.integers(-2 ** 63, 2 ** 63 - 1)
#: What a parameter can hold (bool, int64, double, string and their arrays), ints of any
#: size, and sometimes any YAML value.
param_value = st.one_of(
    st.booleans(), int64, st.integers(), st.integers(-3, 200), any_float, st.floats(0.0, 2.0),
    any_text, st.sampled_from(['kuka', 'pm1', 'auto', 'service', '/joint_states', '~/x',
                               '/moirl/scene', 'inf', 'nan', '']),
    st.lists(st.booleans(), max_size=4), st.lists(int64, max_size=4),
    st.lists(any_float, max_size=4), st.lists(any_text, max_size=4), yaml_value)


def params_files(node: str):
    text = (CONFIG / f'{node}.yaml').read_bytes()
    base = yaml.safe_load(text)
    return st.one_of(mutated(base, param_value), mutated(base, param_value),
                     mutated(base, param_value), mutated_bytes(text))


#: Values that crashed a node before it refused them: sim_node's and demo_recorder's timers
#: overflowed rclpy's int64 ns Timer (TypeError), irl_node's state_dir '~' of no user raised
#: RuntimeError in Path.expanduser.
CRASHERS = {'sim_node': ('publish_rate', '3.76e-130'),
            'demo_recorder': ('status_period', '9223372037.0'),
            'irl_node': ('state_dir', '"~\'"'), 'mpc_node': ('rate_hz', '100.0')}


def with_value(node: str, name: str, text: str) -> bytes:
    """Return config/<node>.yaml with parameter ``name`` set to ``text``."""
    lines = (CONFIG / f'{node}.yaml').read_text().splitlines()
    out = [re.sub(rf'^(\s+){name}:.*$', rf'\g<1>{name}: {text}', x) for x in lines]
    assert out != lines, name
    return ('\n'.join(out) + '\n').encode()


@pytest.mark.parametrize('node', ['sim_node', 'demo_recorder', 'irl_node', 'mpc_node'])
def test_fuzz_params_file(request, tmp_path, capfd, node):
    """A node started with a fuzzed --params-file: it starts, or exits 2 naming the problem.

    Each case starts the node in this process (rclpy.init, the node's validation, its
    teardown: 20-200 ms), so the default is PARAMS_EXAMPLES cases per node.
    """
    node_class = node_classes()[node]
    cases = Cases(f'params file: {node} --params-file FILE (run_node)', request,
                  expect=(), bound_s=180.0)
    path = tmp_path / 'params.yaml'
    (tmp_path / 'config').mkdir()
    (tmp_path / 'config' / 'kuka.yaml').write_bytes((CONFIG / 'kuka.yaml').read_bytes())

    @fuzz_settings(PARAMS_EXAMPLES)
    @given(data=params_files(node))
    @example(data=(CONFIG / f'{node}.yaml').read_bytes())
    @example(data=with_value(node, *CRASHERS[node]))
    def run(data):
        path.write_bytes(file_text(data))
        capfd.readouterr()
        status, _ = cases.call(start_node, node, node_class, path, tmp_path)
        err = capfd.readouterr().err
        assert status in (0, 2), (status, err)
        if status == 2:
            line = next(x for x in err.splitlines() if x.startswith(f'{node}: invalid'))
            assert line.strip(), err
            cases.refused('exit 2')
    run()
    cases.report()
