"""hand_guide and sim_node as real processes over real DDS: enable, drag, bad handles, disable."""

import os
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import PointStamped, PoseStamped
from moirl_ros.robots import load_robot
import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_helpers import DISCOVERY_TIMEOUT_S, process, python_module, wait_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool, Trigger

SIM_NODE = os.path.join(os.path.dirname(sys.executable), 'sim_node')
STREAM = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
#: Two processes that import MuJoCo, Pinocchio and Crocoddyl on a loaded 2-core machine, then
#: discovery: sim_node alone once took 15 s to come up.
STARTUP_TIMEOUT_S = 4 * DISCOVERY_TIMEOUT_S
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)

SCENE_YAML = """\
name: guide_scene
start: [-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0]
boxes:
  - {name: far, position: [-0.6, 0.6, 0.2], size: [0.2, 0.2, 0.4]}
"""


class Probe:
    """The test's side: joint states, commands, the end effector; publishes handles."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('hand_guide_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.states: list[JointState] = []
        self.commands = 0
        self.ee: list[PointStamped] = []
        self.enabled: list[bool] = []
        n = self.node
        n.create_subscription(JointState, '/joint_states', self.states.append, STREAM)
        n.create_subscription(Float64MultiArray, '/effort_controller/commands',
                              self._on_command, STREAM)
        n.create_subscription(PointStamped, '/hand_guide/end_effector', self.ee.append, STREAM)
        n.create_subscription(Bool, '/hand_guide/enabled',
                              lambda m: self.enabled.append(m.data), LATCHED)
        self.handles = n.create_publisher(PoseStamped, '/moirl/handle', STREAM)
        self.enable = n.create_client(SetBool, '/hand_guide/enable')
        self.reset = n.create_client(Trigger, '/sim_node/reset')
        self.robot = load_robot('iiwa14')
        self._data = self.robot.model.createData()

    def _on_command(self, _msg) -> None:
        self.commands += 1

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.005)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.spin()

    def ee_now(self) -> np.ndarray:
        """(3,) the end effector of the latest /joint_states (m)."""
        q = np.array(self.states[-1].position)
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        return self._data.oMf[self.robot.ee_frame_id].translation.copy()

    def call_enable(self, value: bool) -> str:
        future = self.enable.call_async(SetBool.Request(data=value))
        wait_for(future.done, timeout=5.0, what=f'~/enable {value}', spin=self.spin)
        assert future.result().success
        return future.result().message

    def send_handle(self, xyz, *, frame: str = 'world', wxyz=(0.0, 0.0, 0.0, 0.0)) -> None:
        """Publish a handle; all-zero orientation (the default here): position only."""
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in xyz)
        o = msg.pose.orientation
        o.w, o.x, o.y, o.z = (float(v) for v in wxyz)
        self.handles.publish(msg)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


def log_text(path) -> str:
    with open(path, encoding='utf-8', errors='replace') as fh:
        return fh.read()


@pytest.mark.realtime
def test_hand_guiding_drags_the_simulated_arm_and_stops_when_disabled(tmp_path, probe):
    scene = tmp_path / 'scene.yaml'
    scene.write_text(SCENE_YAML)
    sim_log, guide_log = tmp_path / 'sim_node.log', tmp_path / 'hand_guide.log'
    with process([SIM_NODE, '--ros-args', '-p', f'scene_file:={scene}'], log_path=sim_log), \
            process(python_module('moirl_ros.nodes.hand_guide'),
                    log_path=guide_log) as guide:
        wait_for(lambda: probe.states and probe.ee and probe.enabled
                 and probe.enable.service_is_ready()
                 and probe.reset.service_is_ready()
                 and probe.handles.get_subscription_count() >= 1
                 and 'avoiding 1 boxes (far)' in log_text(guide_log),
                 timeout=STARTUP_TIMEOUT_S, spin=probe.spin,
                 what='sim_node states, hand_guide end effector, ~/enable, the scene')
        assert probe.enabled[-1] is False
        # Disabled: the end effector is published, no command is.
        probe.spin_for(0.5)
        assert probe.commands == 0
        ee = probe.ee[-1].point
        assert probe.ee[-1].header.frame_id == 'world'
        x0 = probe.ee_now()
        assert np.linalg.norm(np.array([ee.x, ee.y, ee.z]) - x0) < 5e-3

        # Enabled: torques per joint state, the handle at the end effector (no jump).
        assert 'enabled' in probe.call_enable(True)
        wait_for(lambda: probe.commands > 50, timeout=10.0, what='hand_guide commands',
                 spin=probe.spin)
        assert probe.enabled[-1] is True
        probe.spin_for(0.5)
        assert np.linalg.norm(probe.ee_now() - x0) < 5e-3

        # A handle 10 cm away: the arm follows it.
        target = x0 + np.array([0.0, 0.1, 0.0])
        probe.send_handle(target)
        wait_for(lambda: np.linalg.norm(probe.ee_now() - target) < 0.01, timeout=10.0,
                 what='the end effector at the handle', spin=probe.spin)

        # Bad handles: logged naming the problem, the node goes on where it was. (One at a
        # time: the handle topic keeps only the latest.)
        probe.send_handle(target + 0.2, frame='iiwa_link_0')
        wait_for(lambda: "frame_id 'iiwa_link_0' is not the scene frame 'world'"
                 in log_text(guide_log), timeout=5.0, spin=probe.spin,
                 what='the handle in another frame logged')
        nan = target.copy()
        nan[1] = float('nan')
        probe.send_handle(nan)
        wait_for(lambda: 'is not finite' in log_text(guide_log), timeout=5.0, spin=probe.spin,
                 what='the NaN handle logged')
        assert f'position [{float(target[0])!r}, nan, {float(target[2])!r}] is not finite' \
            in log_text(guide_log)
        probe.send_handle(target, wxyz=(0.5, 0.5, 0.5, 0.0))
        wait_for(lambda: 'is not a unit quaternion' in log_text(guide_log), timeout=5.0,
                 spin=probe.spin, what='the non-unit orientation logged')
        n = probe.commands
        probe.spin_for(0.5)
        assert probe.commands > n and guide.poll() is None
        assert np.linalg.norm(probe.ee_now() - target) < 0.01

        # sim_node's ~/reset while guiding: the arm back at its start stays there (the handle
        # is put back at the end effector), it is not pulled to the old handle.
        future = probe.reset.call_async(Trigger.Request())
        wait_for(future.done, timeout=5.0, what='sim_node ~/reset', spin=probe.spin)
        wait_for(lambda: 'handle put back at the end effector' in log_text(guide_log),
                 timeout=5.0, what='the handle put back', spin=probe.spin)
        probe.spin_for(1.0)
        assert np.linalg.norm(probe.ee_now() - x0) < 0.01

        # Disabled: no more commands; sim_node holds the arm after its command timeout.
        assert probe.call_enable(False) == 'disabled'
        probe.spin_for(0.3)                  # commands in flight
        n = probe.commands
        probe.spin_for(1.0)
        assert probe.commands == n
        assert probe.enabled[-1] is False
        wait_for(lambda: 'holding position with gravity compensation' in log_text(sim_log),
                 timeout=5.0, what='the sim holding', spin=probe.spin)

        guide.send_signal(signal.SIGINT)
        assert guide.wait(timeout=10) == 0
    text = log_text(guide_log)
    assert 'stopping after' in text and 'handles and' in text, text
    assert 'Traceback' not in text and 'Exception in' not in text, text
    assert 'penetrates obstacle' not in log_text(sim_log)


@pytest.mark.parametrize('args, words', [
    (['-p', 'stiffness:=-1.0'], 'parameter stiffness must be a finite number > 0, got -1.0'),
    (['-p', 'max_force:=0'], 'parameter max_force must be a finite number > 0, got 0.0'),
    (['-p', 'limit_margin:=3.0'], 'parameter limit_margin must be less than half the smallest '
                                  'joint range of iiwa14'),
    (['-p', 'robot_name:=r2d2'], "parameter robot_name: unknown robot 'r2d2'"),
    (['-p', 'handle_topic:=not a topic'], 'parameter handle_topic must be a topic name'),
    (['-p', 'end_effector_rate:=-1.0'], 'parameter end_effector_rate must be a finite number '
                                        '>= 0, got -1.0'),
    (['-p', 'handle_topic:=/joint_states'], 'parameters joint_states_topic and handle_topic '
                                            'both name /joint_states'),
])
def test_bad_parameters_exit_2_naming_them(args, words):
    done = subprocess.run(python_module('moirl_ros.nodes.hand_guide', '--ros-args', *args),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert words in done.stderr, done.stderr


def test_help_lists_the_parameters():
    done = subprocess.run(python_module('moirl_ros.nodes.hand_guide', '--help'),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0
    assert 'stiffness' in done.stdout and 'handle_topic' in done.stdout


@pytest.mark.realtime
def test_enabled_from_the_start_holds_the_arm_where_it_is(tmp_path, probe):
    scene = tmp_path / 'scene.yaml'
    scene.write_text(SCENE_YAML)
    guide_log = tmp_path / 'hand_guide.log'
    with process([SIM_NODE, '--ros-args', '-p', f'scene_file:={scene}'],
                 log_path=tmp_path / 'sim_node.log'), \
            process(python_module('moirl_ros.nodes.hand_guide', '--ros-args', '-p',
                                  'enabled:=true'), log_path=guide_log):
        wait_for(lambda: probe.states and probe.commands > 50, timeout=STARTUP_TIMEOUT_S,
                 spin=probe.spin, what='hand_guide commanding from the start')
        assert probe.enabled[-1] is True
        x0 = probe.ee_now()
        probe.spin_for(1.0)
        assert np.linalg.norm(probe.ee_now() - x0) < 5e-3
    assert 'handle placed at the end effector' in log_text(guide_log)
