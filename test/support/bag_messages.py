"""Deterministic rclpy messages for the bag tests (and the writer the bag tests kill)."""

from __future__ import annotations

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose
from moirl_msgs.msg import Demonstration, Scene
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from shape_msgs.msg import SolidPrimitive
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

JOINTS = [f'iiwa_joint_{i}' for i in range(1, 8)]
#: Bag time of joint state j of demonstration k, ns (250 Hz streams, 10 s apart).
T0_NS = 1_700_000_000_000_000_000
JS_PERIOD_NS = 4_000_000


def scene(k: int = 0) -> Scene:
    """Return a Scene with awkward floats (not exactly representable in decimal)."""
    msg = Scene(robot_name='iiwa14', name=f'kuka_{k}')
    msg.header.frame_id = 'world'
    msg.header.stamp.sec = 100 + k
    msg.goal = Point(x=0.5 + k / 3.0, y=-0.25, z=0.6000000000000001)
    box = SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.1, 0.2, 0.30000000000000004])
    msg.obstacles = [box]
    pose = Pose()
    pose.position.x = 0.4 + 1e-15 * k
    pose.orientation.w = 1.0
    msg.obstacle_poses = [pose]
    msg.joint_names = JOINTS
    msg.start_positions = [0.1 * i + 1e-12 * k for i in range(7)]
    return msg


def demonstration(k: int, knots: int = 11) -> Demonstration:
    """Demonstration number k ('demo-000k') with ``knots`` trajectory points."""
    trajectory = JointTrajectory(joint_names=JOINTS)
    for i in range(knots):
        trajectory.points.append(JointTrajectoryPoint(
            positions=[(i + k) / 3.0 + j * 1e-9 for j in range(7)],
            velocities=[-(i + 1) / 7.0] * 7, effort=[1e-300 * i, 5e-324, -0.0, 1.5, 2.5, 3.5, 7.0],
            time_from_start=Duration(sec=0, nanosec=10_000_000 * i)))
    msg = Demonstration(id=f'demo-{k:04d}', scene=scene(k), joint_names=JOINTS,
                        trajectory=trajectory)
    msg.header.frame_id = 'world'
    msg.header.stamp.sec = 200 + k
    msg.header.stamp.nanosec = 123456789
    return msg


def joint_state(k: int, j: int) -> JointState:
    msg = JointState(name=JOINTS, position=[k + j / 1000.0 + i / 7.0 for i in range(7)],
                     velocity=[j / 3.0] * 7, effort=[-j / 11.0] * 7)
    stamp = joint_state_time(k, j)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    return msg


def joint_state_time(k: int, j: int) -> int:
    return T0_NS + k * 10_000_000_000 + j * JS_PERIOD_NS


def joint_stream(k: int, n: int) -> list[tuple[int, bytes]]:
    """(bag time, raw CDR) of n joint states of demonstration k."""
    return [(joint_state_time(k, j), serialize_message(joint_state(k, j))) for j in range(n)]


def demo_time(k: int, n: int) -> int:
    """Bag time of demonstration k's Scene and Demonstration (after its n joint states)."""
    return joint_state_time(k, n)
