"""Each moirl_msgs message published in this process arrives field for field in another."""

import json
import os
import sys

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose
from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus, Scene
from moirl_ros.msg_utils import message_to_dict
import pytest
import rclpy
from rclpy.qos import QoSDurabilityPolicy, QoSProfile
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
from shape_msgs.msg import SolidPrimitive
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

HERE = os.path.dirname(os.path.abspath(__file__))


def make_scene() -> Scene:
    scene = Scene(robot_name='iiwa14', name='kuka')
    scene.header.frame_id = 'world'
    scene.header.stamp.sec = 12
    scene.goal = Point(x=0.5, y=-0.25, z=0.6000000000000001)
    box = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.1, 0.2, 0.30000000000000004])
    scene.obstacles = [box, box]
    pose = Pose()
    pose.position.x = 0.4
    pose.orientation.w = 1.0
    scene.obstacle_poses = [pose, Pose()]
    scene.obstacle_names = ['pillar', 'shelf']
    scene.joint_names = [f'A{i}' for i in range(1, 8)]
    scene.start_positions = [0.1 * i + 1e-12 for i in range(7)]
    return scene


def make_messages() -> dict:
    scene = make_scene()
    trajectory = JointTrajectory(joint_names=scene.joint_names)
    for k in range(3):
        trajectory.points.append(JointTrajectoryPoint(
            positions=[k / 3.0] * 7, velocities=[-k / 7.0] * 7, effort=[1e-300 * k] * 7,
            time_from_start=Duration(sec=0, nanosec=10_000_000 * k)))
    demonstration = Demonstration(id='demo-0001', scene=scene, joint_names=scene.joint_names,
                                  trajectory=trajectory)
    weights = CostWeights(iteration=4, feature_names=['running/goal', 'terminal/goal'],
                          values=[0.123456789012345, 1.0 / 3.0], source=CostWeights.SOURCE_IRL)
    status = IrlStatus(iteration=4, step_accepted=True, alpha=0.25, m1=1.5e-9, m2=0.0625,
                       cost_gap=-0.0123, window_size=3, demonstrations=2, converged=False,
                       finished=True,
                       message='step accepted',
                       wall_time_s=0.0123)
    return {'/rt/scene': scene, '/rt/demonstration': demonstration, '/rt/weights': weights,
            '/rt/irl_status': status}


def test_every_message_round_trips_between_processes(tmp_path):
    messages = make_messages()
    out = tmp_path / 'received.jsonl'
    out.touch()
    specs = [f'{topic}=moirl_msgs/msg/{type(msg).__name__}' for topic, msg in messages.items()]
    rclpy.init()
    node = rclpy.create_node('roundtrip_publisher')
    try:
        qos = QoSProfile(depth=10, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        publishers = {t: node.create_publisher(type(m), t, qos) for t, m in messages.items()}
        argv = [sys.executable, os.path.join(HERE, 'support', 'echo_messages.py'), str(out),
                *specs]
        with process(argv, log_path=tmp_path / 'echo.log') as echo:
            wait_for(lambda: all(p.get_subscription_count() > 0 for p in publishers.values()),
                     timeout=DISCOVERY_TIMEOUT_S, what='the echo process to subscribe')
            for topic, msg in messages.items():
                publishers[topic].publish(msg)

            def received():
                assert echo.poll() is None, (tmp_path / 'echo.log').read_text()
                return len(out.read_text().splitlines()) >= len(messages)

            wait_for(received, timeout=DISCOVERY_TIMEOUT_S, what='all four messages to arrive')
    finally:
        node.destroy_node()
        rclpy.shutdown()
    got = {}
    for line in out.read_text().splitlines():
        record = json.loads(line)
        got[record['topic']] = record['message']
    for topic, msg in messages.items():
        assert got[topic] == message_to_dict(msg), topic


@pytest.mark.parametrize('message_type', [Scene, Demonstration, CostWeights, IrlStatus])
def test_message_contract_fields(message_type):
    """The field names the nodes rely on (fields may grow, these stay)."""
    required = {
        Scene: {'header', 'robot_name', 'goal', 'obstacles', 'obstacle_poses',
                'start_positions', 'joint_names'},
        Demonstration: {'header', 'id', 'scene', 'joint_names', 'trajectory'},
        CostWeights: {'header', 'iteration', 'feature_names', 'values', 'source'},
        IrlStatus: {'header', 'iteration', 'step_accepted', 'alpha', 'm1', 'm2', 'cost_gap',
                    'window_size', 'converged', 'finished', 'message', 'wall_time_s'},
    }[message_type]
    assert required <= set(message_type.get_fields_and_field_types())
