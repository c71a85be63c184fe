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


def _scene_msg(scene, **changes):
    """Return a moirl_msgs/Scene of ``scene`` (a SceneSpec) with some fields changed."""
    from moirl_ros.conversions import scene_to_msg, SceneSpec
    fields = {'name': scene.name, 'robot_name': scene.robot_name, 'boxes': scene.boxes,
              'goal': scene.goal, 'joint_names': scene.joint_names, 'start': scene.start,
              'frame_id': scene.frame_id}
    fields.update(changes)
    return scene_to_msg(SceneSpec(**fields))


def test_reset_and_scene_edits(tmp_path, probe):
    from moirl_ros.robots import Box
    from std_srvs.srv import Trigger

    params, scene_file = write_params(tmp_path)
    scene = load_scene(scene_file)[0]
    start = np.array(scene.start)
    log = tmp_path / 'sim_node.log'
    scenes = []
    probe.node.create_subscription(SceneMsg, '/moirl/scene', scenes.append, LATCHED)
    edits = probe.node.create_publisher(SceneMsg, '/sim_node/scene', LATCHED)
    reset = probe.node.create_client(Trigger, '/sim_node/reset')
    with process([SIM_NODE, '--ros-args', '--params-file', params], log_path=log) as proc:
        probe.wait_for_sim()
        wait_for(lambda: scenes and reset.service_is_ready()
                 and edits.get_subscription_count() >= 1, timeout=DISCOVERY_TIMEOUT_S,
                 what='the latched scene, ~/reset and ~/scene', spin=probe.spin)

        # Torque joint 1 away from the start, then ~/reset: back at rest at the start, held.
        push = np.array(probe.latest().effort)
        push[0] += 4.0

        def pushed() -> bool:
            probe.send(push)
            probe.spin_for(0.02)
            return abs(probe.latest().position[0] - start[0]) > 0.01

        wait_for(pushed, timeout=5.0, what='joint 1 pushed off the start')
        probe.spin_for(0.1)              # the commands in flight arrive before the reset
        future = reset.call_async(Trigger.Request())
        wait_for(future.done, timeout=5.0, what='the ~/reset response', spin=probe.spin)
        assert future.result().success, future.result().message
        wait_for(lambda: np.abs(np.array(probe.latest().position) - start).max() < 1e-3,
                 timeout=5.0, what='the arm back at the start', spin=probe.spin)
        assert np.abs(np.array(probe.latest().velocity)).max() < 1e-2
        probe.spin_for(0.5)              # held: no command since, and it stays there
        assert np.abs(np.array(probe.latest().position) - start).max() < 1e-3
        assert np.abs(np.array(probe.latest().velocity)).max() < 1e-2
        assert 'holding position with gravity compensation' not in log_text(log)

        def publish_and_wait(msg, words):
            count = len(scenes)
            edits.publish(msg)
            wait_for(lambda: words in log_text(log), timeout=5.0, what=repr(words),
                     spin=probe.spin)
            return count

        # A box moved: moved in place, republished on /moirl/scene with a new stamp.
        left, top = scene.boxes
        moved = Box('left', left.position + np.array([0.0, -0.1, 0.0]), left.half_extents,
                    left.rotation)
        before = scenes[-1].header.stamp
        edits.publish(_scene_msg(scene, boxes=(moved, top), start=np.zeros(0),
                                 joint_names=()))
        wait_for(lambda: len(scenes) >= 2, timeout=5.0, what='the moved scene',
                 spin=probe.spin)
        got = scene_from_msg(scenes[-1])
        assert np.allclose(got.boxes[0].position, moved.position)
        assert np.allclose(got.start, start)        # no start in the edit: the scene's kept
        stamp = scenes[-1].header.stamp
        assert (stamp.sec, stamp.nanosec) > (before.sec, before.nanosec)
        assert '(model rebuilt)' not in log_text(log)
        # A box added and the goal moved: rebuilt, the arm where it was.
        q_before = np.array(probe.latest().position)
        extra = Box('extra', np.array([-0.5, 0.5, 0.2]), np.full(3, 0.05))
        new_start = start + 0.05
        edits.publish(_scene_msg(scene, boxes=(moved, top, extra), goal=[0.5, 0.2, 0.5],
                                 start=new_start, name='edited'))
        wait_for(lambda: len(scenes) >= 3, timeout=5.0, what='the rebuilt scene',
                 spin=probe.spin)
        got = scene_from_msg(scenes[-1])
        assert [b.name for b in got.boxes] == ['left', 'top', 'extra'] and got.name == 'edited'
        assert np.allclose(got.goal, [0.5, 0.2, 0.5]) and np.allclose(got.start, new_start)
        wait_for(lambda: '(model rebuilt)' in log_text(log), timeout=5.0,
                 what='the rebuild logged', spin=probe.spin)
        probe.spin_for(0.3)              # states queued before the edit come first
        assert np.abs(np.array(probe.latest().position) - q_before).max() < 1e-3
        # The reset goes to the new start.
        future = reset.call_async(Trigger.Request())
        wait_for(future.done, timeout=5.0, what='the second reset', spin=probe.spin)
        wait_for(lambda: np.abs(np.array(probe.latest().position) - new_start).max() < 1e-3,
                 timeout=5.0, what='the arm at the new start', spin=probe.spin)
        current = scene_from_msg(scenes[-1])

        # Bad scenes: each refused with one error naming the problem, the scene kept.
        from moirl_ros.robots import load_robot
        robot = load_robot('iiwa14')
        import pinocchio as pin
        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, new_start)
        ee_now = data.oMf[robot.ee_frame_id].translation.copy()
        turned = new_start.copy()
        turned[1] -= 1.0                    # a start elsewhere: the box only hits the arm now
        bad = [
            (_scene_msg(current, boxes=(Box('base', np.array([0.0, 0.0, 0.1]),
                                            np.full(3, 0.05)),)), 'inside the robot base'),
            (_scene_msg(current, goal=[3.0, 0.0, 0.5]), 'is out of reach'),
            (_scene_msg(current, robot_name='panda'), "robot_name 'panda' is not the "
                                                      "simulated robot 'iiwa14'"),
            (_scene_msg(current, frame_id='table'), "frame_id 'table' is not the simulation "
                                                    "frame 'world'"),
            (_scene_msg(current, joint_names=tuple(f'j{i}' for i in range(7))),
             "joint_names ['j0'"),
            (_scene_msg(current, boxes=current.boxes + (Box('hit', ee_now, np.full(3, 0.04)),),
                        start=turned),
             "obstacle 'hit' would intersect the arm where it is now"),
            (_scene_msg(current, boxes=current.boxes + (Box('hit', ee_now, np.full(3, 0.04)),)),
             "start configuration collides: iiwa_link_6 with obstacle 'hit'"),
        ]
        for msg, words in bad:
            count = publish_and_wait(msg, words)
            assert len(scenes) == count
        malformed = _scene_msg(current)
        malformed.obstacle_poses[0].position.x = float('nan')
        publish_and_wait(malformed, "box 'left': position must be 3 finite numbers")
        assert log_text(log).count('refused, keeping scene') == len(bad) + 1
        probe.spin_for(0.2)
        assert len(scenes) == 3 and proc.poll() is None
        stop_cleanly(proc, log)
    assert 'Traceback' not in log_text(log)
