"""sim_node as a real process over real DDS: topics, bad commands, timeout hold, lockstep, exit."""

import os
import signal
import subprocess
import sys
import time

from moirl_msgs.msg import Scene as SceneMsg
from moirl_ros.conversions import scene_from_msg, scenes_equal
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
from sensor_msgs.msg import JointState
from sim_bridge.mujoco_sim import MujocoSim
from sim_bridge.scene import load_scene
from std_msgs.msg import Float64MultiArray

SIM_NODE = os.path.join(os.path.dirname(sys.executable), 'sim_node')
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
RATE_HZ = 250.0
TIMEOUT_S = 0.3

SCENE_YAML = """\
name: test_scene
goal: [0.5, 0.3, 0.5]
start: [0.2, 0.5, 0.0, -1.1, 0.0, 0.8, 0.0]
boxes:
  - {name: left, position: [0.4, -0.6, 0.3], size: [0.2, 0.2, 0.6]}
  - {name: top, position: [0.0, 0.0, 1.8], half_extents: [0.1, 0.1, 0.05], rpy: [0, 0, 0.3]}
"""


def write_params(tmp_path, **overrides) -> tuple[str, str]:
    scene = tmp_path / 'scene.yaml'
    scene.write_text(SCENE_YAML)
    params = {'scene_file': str(scene), 'publish_rate': RATE_HZ,
              'command_timeout': TIMEOUT_S, **overrides}
    lines = ['sim_node:', '  ros__parameters:']
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else repr(value)
        lines.append(f'    {key}: {text}')
    path = tmp_path / 'sim_params.yaml'
    path.write_text('\n'.join(lines) + '\n')
    return str(path), str(scene)


class Probe:
    """The test's side of the graph: records /joint_states, publishes commands."""

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.states: list[tuple[float, JointState]] = []
        self.node.create_subscription(JointState, '/joint_states', self._on_state, STREAM)
        self.commands = self.node.create_publisher(
            Float64MultiArray, '/effort_controller/commands', STREAM)

    def _on_state(self, msg: JointState) -> None:
        self.states.append((time.monotonic(), msg))

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.005)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin()

    def wait_for_sim(self) -> None:
        wait_for(lambda: self.node.count_publishers('/joint_states') >= 1
                 and self.node.count_subscribers('/effort_controller/commands') >= 1
                 and self.states, timeout=DISCOVERY_TIMEOUT_S,
                 what='sim_node publishing /joint_states and subscribing commands',
                 spin=self.spin)

    def send(self, values) -> None:
        self.commands.publish(Float64MultiArray(data=[float(v) for v in values]))

    def latest(self) -> JointState:
        return self.states[-1][1]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe():
    p = Probe('sim_test_probe')
    yield p
    p.close()


def log_text(path) -> str:
    with open(path, encoding='utf-8', errors='replace') as fh:
        return fh.read()


def stop_cleanly(proc: subprocess.Popen, log) -> None:
    """Ctrl-C: exit 0, the one-line summary logged, no callback failing on the way out."""
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
    text = log_text(log)
    assert 'stopping after' in text and 'Exception in' not in text, text


def test_sim_node_publishes_rejects_bad_commands_and_holds_after_timeout(tmp_path, probe):
    params, scene_file = write_params(tmp_path)
    log = tmp_path / 'sim_node.log'
    with process([SIM_NODE, '--ros-args', '--params-file', params], log_path=log) as proc:
        probe.wait_for_sim()

        # A stream, not one message (its rate is bench/bench_sim.py's: a shared machine
        # makes a timed assertion flaky).
        probe.states.clear()
        wait_for(lambda: len(probe.states) >= 10, timeout=DISCOVERY_TIMEOUT_S,
                 what='10 joint states', spin=probe.spin)
        msg = probe.latest()
        assert len(msg.name) == len(msg.position) == len(msg.velocity) == len(msg.effort) == 7
        start = np.array(load_scene(scene_file)[0].start)
        # Gravity-compensated hold before any command: the arm stays at the scene's start.
        assert np.abs(np.array(msg.position) - start).max() < 1e-3

        # Late joiner: subscribe to the scene long after it was published (transient_local).
        scenes = []
        probe.node.create_subscription(SceneMsg, '/moirl/scene', scenes.append, LATCHED)
        wait_for(lambda: scenes, timeout=DISCOVERY_TIMEOUT_S, what='/moirl/scene (latched)',
                 spin=probe.spin)
        assert scenes_equal(scene_from_msg(scenes[0]), load_scene(scene_file)[0])
        assert scenes[0].name == 'test_scene' and len(scenes[0].obstacles) == 2

        # A good command: the holding torque plus 3 N m on joint 1 turns the arm about z.
        good = np.array(msg.effort)
        good[0] += 3.0
        for _ in range(10):
            probe.send(good)
            probe.spin_for(0.02)
        # Bad commands: wrong length, NaN, inf - rejected, logged, the node keeps going.
        probe.send(good[:5])
        bad = good.copy()
        bad[2] = float('nan')
        probe.send(bad)
        bad[2] = float('inf')
        for _ in range(5):
            probe.send(bad)
        n_before = len(probe.states)
        probe.spin_for(0.1)
        assert len(probe.states) > n_before + 10, 'sim_node stopped publishing'
        assert proc.poll() is None
        wait_for(lambda: 'has 5 values, expected 7' in log_text(log)
                 and '(iiwa_joint_3) is nan' in log_text(log), timeout=5.0,
                 what='rejections logged', spin=probe.spin)
        # Rate-limited: 7 rejections within a fraction of a second give 2 log lines.
        assert log_text(log).count('rejected effort command') <= 3
        # The last good command is held: joint 1 keeps accelerating until the timeout.
        assert probe.latest().velocity[0] > 0.05

        # Commands stopped: after the timeout the arm is held where it was.
        wait_for(lambda: 'holding position with gravity compensation' in log_text(log),
                 timeout=5.0, what='the timeout hold', spin=probe.spin)
        probe.spin_for(1.0)  # the critically damped hold settles (5 Hz)
        q1 = np.array(probe.latest().position)
        probe.spin_for(1.0)
        q2 = np.array(probe.latest().position)
        assert np.abs(q2 - q1).max() < 2e-3
        assert np.abs(np.array(probe.latest().velocity)).max() < 5e-3
        assert q2[0] > start[0] + 0.01  # it did move before the hold

        stop_cleanly(proc, log)
    assert 'Traceback' not in log_text(log)


def test_lockstep_advances_exactly_one_period_per_command_like_the_plain_sim(tmp_path,
                                                                             probe):
    start = [0.1, 0.4, 0.0, -1.0, 0.0, 0.7, 0.0]  # overrides the scene file's start
    params, scene_file = write_params(tmp_path, lockstep=True, lockstep_period=0.005,
                                      start_configuration=start)
    log = tmp_path / 'sim_node.log'
    scene = load_scene(scene_file)[0]
    reference = MujocoSim(scene.robot_name, scene.geometry, q0=start)
    with process([SIM_NODE, '--ros-args', '--params-file', params], log_path=log) as proc:
        probe.wait_for_sim()
        first = probe.latest()  # the start state, republished until the first command
        assert list(first.position) == start

        def stamp_ns(msg):
            return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec

        t0 = stamp_ns(first)
        effort = np.array(first.effort)
        for k in range(30):
            torque = effort + np.sin(0.3 * k + np.arange(7))  # a varying, known sequence
            if k == 10:
                torque[1] = float('nan')  # rejected: the previous torque acts for one period
            else:
                reference.apply(torque)
            reference.step(5)
            probe.send(torque)
            expected = t0 + (k + 1) * 5_000_000
            wait_for(lambda: stamp_ns(probe.latest()) == expected, timeout=5.0,
                     what=f'joint state after command {k}', spin=probe.spin)
            msg = probe.latest()
            np.testing.assert_array_equal(msg.position, reference.state().q)
            np.testing.assert_array_equal(msg.velocity, reference.state().v)
        probe.spin_for(0.1)
        # Exactly one state per command, none in between and none after.
        after = [stamp_ns(m) for _, m in probe.states if stamp_ns(m) > t0]
        assert after == [t0 + (k + 1) * 5_000_000 for k in range(30)]
        stop_cleanly(proc, log)
    assert 'is nan' in log_text(log)


def test_sim_node_help_exits_0():
    result = subprocess.run([SIM_NODE, '--help'], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0
    assert 'publish_rate' in result.stdout and 'lockstep' in result.stdout


def test_sim_node_refuses_bad_parameters_naming_them(tmp_path):
    params, _ = write_params(tmp_path, publish_rate=-5.0)
    result = subprocess.run([SIM_NODE, '--ros-args', '--params-file', params],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert 'publish_rate must be a positive number' in result.stderr
    # A start beyond a joint limit (MuJoCo threw the arm about), a step too small to run.
    for change, words in (({'start_configuration': [100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]},
                           'iiwa_joint_1 100 rad not in [-2.967, 2.967]'),
                          ({'timestep': 1e-9}, 'parameter timestep must be >= 1e-05 s'),
                          # It would wait for its own /clock and simulate nothing, silently.
                          ({'use_sim_time': True}, 'parameter use_sim_time: sim_node is the '
                           'simulation, it runs on the wall clock')):
        params, _ = write_params(tmp_path, **change)
        result = subprocess.run([SIM_NODE, '--ros-args', '--params-file', params],
                                capture_output=True, text=True, timeout=30)
        assert result.returncode == 2 and words in result.stderr, result.stderr
