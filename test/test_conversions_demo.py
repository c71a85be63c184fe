"""moirl_ros.conversions, demonstration section: Demonstration, CostWeights and JointState."""

import math

from builtin_interfaces.msg import Time
from moirl_msgs.msg import CostWeights, Scene
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidWeightsError)
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

NAMES = [f'iiwa_joint_{i}' for i in range(1, 8)]


def make_scene() -> Scene:
    scene = Scene(robot_name='iiwa14', name='kuka', joint_names=NAMES,
                  start_positions=[0.1 * i for i in range(7)])
    scene.header.frame_id = 'world'
    scene.goal.x, scene.goal.y, scene.goal.z = 0.5, -0.25, 0.6
    return scene


def make_trajectory(horizon=57, dt=0.01, seed=0) -> Trajectory:
    rng = np.random.default_rng(seed)
    # Values no decimal round trip would survive: the conversion must carry float64 exactly.
    return Trajectory(xs=rng.normal(size=(horizon + 1, 14)) / 3.0,
                      us=rng.normal(size=(horizon, 7)) * 1e3 / 7.0, dt=dt)


def demo_msg(traj=None, **kwargs):
    return conversions.demonstration_to_msg(
        make_trajectory() if traj is None else traj, scene_msg=make_scene(), joint_names=NAMES,
        demo_id='demo-0001', **kwargs)


@pytest.mark.parametrize('dt', [0.01, 0.05, 0.002])
def test_trajectory_round_trips_exactly_through_a_demonstration(dt):
    traj = make_trajectory(dt=dt)
    msg = demo_msg(traj, stamp=Time(sec=5, nanosec=7))
    assert msg.id == 'demo-0001' and msg.header.stamp.sec == 5
    assert list(msg.joint_names) == NAMES and list(msg.trajectory.joint_names) == NAMES
    assert msg.scene.name == 'kuka' and len(msg.trajectory.points) == 58
    last = msg.trajectory.points[-1]
    np.testing.assert_array_equal(last.effort, traj.us[-1])  # the last knot repeats u_{T-1}
    assert last.time_from_start.sec * 10**9 + last.time_from_start.nanosec == round(57 * dt * 1e9)
    back, names, scene = conversions.demonstration_from_msg(msg)
    np.testing.assert_array_equal(back.xs, traj.xs)
    np.testing.assert_array_equal(back.us, traj.us)
    assert back.dt == dt and names == NAMES and scene is msg.scene


def test_demonstration_survives_serialisation():
    from rclpy.serialization import deserialize_message

    from moirl_msgs.msg import Demonstration

    traj = make_trajectory()
    again = deserialize_message(serialize_message(demo_msg(traj)), Demonstration)
    back, _, scene = conversions.demonstration_from_msg(again)
    np.testing.assert_array_equal(back.xs, traj.xs)
    assert scene.robot_name == 'iiwa14'


def rosbags_object(msg, msgtype):
    """``msg`` as rosbags deserialises it (what a bag reader hands to the conversions)."""
    from moirl_ros.bags import make_typestore

    store = make_typestore()
    msgdef = store.get_msgdef(msgtype)
    # Decoded without rosbags' trailing-bytes check: rclpy's serialize_message pads its
    # buffer to an estimated size (see DemoRecorder._cdr).
    obj, _ = msgdef.deserialize_cdr_le(bytes(serialize_message(msg))[4:], 0, msgdef.cls, store)
    return obj


def test_demonstration_from_a_rosbags_object():
    """Deserialised messages of rosbags (numpy arrays, dataclasses) convert the same way."""
    traj = make_trajectory()
    obj = rosbags_object(demo_msg(traj), 'moirl_msgs/msg/Demonstration')
    assert isinstance(obj.trajectory.points[0].positions, np.ndarray)
    back, names, scene = conversions.demonstration_from_msg(obj)
    np.testing.assert_array_equal(back.xs, traj.xs)
    np.testing.assert_array_equal(back.us, traj.us)
    assert back.dt == 0.01 and names == NAMES and scene.name == 'kuka'

    js = JointState(name=NAMES[:2], position=[1.0, 2.0], velocity=[], effort=[3.0, 4.0])
    js_obj = rosbags_object(js, 'sensor_msgs/msg/JointState')
    q, v, tau = conversions.joint_state_arrays(js_obj, joint_names=NAMES[1::-1],
                                               require_velocity=False)
    assert q.tolist() == [2.0, 1.0] and v is None and tau.tolist() == [4.0, 3.0]

    weights = conversions.weights_to_msg(['running/goal'], [2.5], iteration=1, source='irl')
    w_obj = rosbags_object(weights, 'moirl_msgs/msg/CostWeights')
    assert conversions.weights_from_msg(w_obj) == {'running/goal': 2.5}


def _set(msg, case):
    points = msg.trajectory.points
    if case == 'nan':
        points[3].positions[2] = math.nan
    elif case == 'inf_velocity':
        points[0].velocities[0] = math.inf
    elif case == 'short_positions':
        points[4].positions = points[4].positions[:6]
    elif case == 'missing_velocities':
        points[1].velocities = []
    elif case == 'missing_efforts':
        points[2].effort = []
    elif case == 'non_constant_dt':
        points[10].time_from_start.nanosec += 2_000_000
    elif case == 'not_from_zero':
        for p in points:
            p.time_from_start.nanosec += 1000
    elif case == 'two_knots':
        msg.trajectory.points = points[:2]
    elif case == 'no_names':
        msg.joint_names = []
    elif case == 'duplicate_names':
        msg.joint_names = NAMES[:6] + NAMES[:1]
    elif case == 'trajectory_names':
        msg.trajectory.joint_names = NAMES[::-1]
    elif case == 'scene_order':
        msg.joint_names = NAMES[::-1]
        msg.trajectory.joint_names = NAMES[::-1]
    elif case == 'scene_count':
        msg.scene.joint_names = NAMES[:6]
    elif case == 'all_at_zero':
        for p in points:
            p.time_from_start.sec, p.time_from_start.nanosec = 0, 0
    return msg


@pytest.mark.parametrize('case, match', [
    ('nan', 'knot 3 positions hold NaN'),
    ('inf_velocity', 'knot 0 velocities hold NaN or infinite'),
    ('short_positions', 'knot 4 has 6 positions for 7 joints'),
    ('missing_velocities', 'knot 1 has 0 velocities'),
    ('missing_efforts', 'knot 2 has 0 effort'),
    ('non_constant_dt', 'time step is not constant'),
    ('not_from_zero', 'time_from_start of knot 0'),
    ('two_knots', 'has 2 knots; at least 3'),
    ('no_names', 'no joint names'),
    ('duplicate_names', 'repeats joint names'),
    ('trajectory_names', 'trajectory joint names'),
    ('scene_order', r"joints \['iiwa_joint_7', .* are not in the order of its scene 'kuka'"),
    ('scene_count', r"has 7 joints .*; its scene 'kuka' has 6: \['iiwa_joint_1'"),
    ('all_at_zero',
     r'time_from_start does not advance \(the last knot, 57, is at 0 s like knot 0\)'),
])
def test_bad_demonstration_messages_raise_naming_the_problem(case, match):
    with pytest.raises(InvalidDemonstrationError, match=match):
        conversions.demonstration_from_msg(_set(demo_msg(), case))


def test_demonstration_to_msg_rejects_bad_trajectories():
    bad = Trajectory(xs=np.full((5, 14), np.nan), us=np.zeros((4, 7)), dt=0.01)
    with pytest.raises(InvalidDemonstrationError, match='NaN'):
        demo_msg(bad)
    with pytest.raises(InvalidDemonstrationError, match='state dimension is 14, expected nx=12'):
        conversions.demonstration_to_msg(make_trajectory(), scene_msg=make_scene(),
                                         joint_names=NAMES[:6], demo_id='x')


def test_weights_round_trip():
    names = ['running/goal', 'running/xreg', 'terminal/goal']
    values = np.array([1.0 / 3.0, 0.0, 1e-300])
    msg = conversions.weights_to_msg(names, values, iteration=4, source=CostWeights.SOURCE_IRL,
                                     stamp=Time(sec=1))
    assert msg.iteration == 4 and msg.source == 'irl' and msg.header.stamp.sec == 1
    back = conversions.weights_from_msg(msg)
    assert list(back) == names and list(back.values()) == values.tolist()
    # Over the wire and back, too.
    from rclpy.serialization import deserialize_message
    again = deserialize_message(serialize_message(msg), CostWeights)
    assert conversions.weights_from_msg(again) == back


@pytest.mark.parametrize('names, values, match', [
    (['a', 'b'], [1.0], '2 feature names but 1 weight values'),
    (['a', 'b'], [1.0, math.nan], r"weights of \['b'\] are NaN or infinite"),
    (['a', 'b'], [math.inf, 1.0], r"weights of \['a'\] are NaN"),
    (['a', 'b'], [1.0, -0.5], r"weights must be >= 0, got \{'b': -0.5\}"),
    (['a', 'a'], [1.0, 2.0], r"feature names repeat: \['a'\]"),
    (['a', ''], [1.0, 2.0], 'a feature name is empty'),
])
def test_bad_weights_raise(names, values, match):
    msg = CostWeights(feature_names=names, values=values)
    with pytest.raises(InvalidWeightsError, match=match):
        conversions.weights_from_msg(msg)
    with pytest.raises(InvalidWeightsError, match=match):
        conversions.weights_to_msg(names, values, iteration=0, source='file')


@pytest.mark.parametrize('duration', [math.inf, math.nan, -0.05])
def test_weights_with_a_bad_duration_raise(duration):
    msg = CostWeights(feature_names=['a'], values=[1.0], duration_s=duration)
    with pytest.raises(InvalidWeightsError, match=r'duration_s must be finite and >= 0'):
        conversions.weights_from_msg(msg)
    with pytest.raises(InvalidWeightsError, match=r'duration_s must be finite and >= 0'):
        conversions.weights_to_msg(['a'], [1.0], iteration=0, source='file',
                                   duration_s=duration)


def test_joint_state_arrays_ignores_joints_that_are_not_the_robots():
    # A gripper beside the arm, its finger not even measured (NaN): the arm's state is read.
    msg = JointState(name=NAMES[:3] + ['finger'] + NAMES[3:],
                     position=[*range(3), math.nan, *range(3, 7)],
                     velocity=[0.5] * 8)
    q, v, _ = conversions.joint_state_arrays(msg, joint_names=NAMES)
    np.testing.assert_array_equal(q, np.arange(7.0))
    np.testing.assert_array_equal(v, np.full(7, 0.5))


def test_joint_state_arrays_reorders_by_name():
    msg = JointState(name=NAMES[::-1], position=list(range(7)), velocity=[0.5] * 7)
    q, v, tau = conversions.joint_state_arrays(msg, joint_names=NAMES)
    assert q.tolist() == list(range(6, -1, -1)) and v.tolist() == [0.5] * 7 and tau is None
    arrays = conversions.joint_state_arrays(msg)
    assert arrays.position.tolist() == list(range(7))
    assert conversions.time_to_seconds(Time(sec=3, nanosec=500_000_000)) == 3.5


@pytest.mark.parametrize('kwargs, match', [
    ({'position': [0.0] * 6}, '7 names but 6 position values'),
    ({'velocity': [0.0] * 8}, '7 names but 8 velocity values'),
    ({'effort': [0.0] * 3}, '7 names but 3 effort values'),
    ({'position': [0.0] * 6 + [math.nan]}, r"position is NaN or infinite for \['iiwa_joint_7'\]"),
    ({'velocity': [math.inf] + [0.0] * 6}, 'velocity is NaN or infinite'),
    ({'name': NAMES[:6] + ['gripper']},
     r"missing \['iiwa_joint_7'\] \(it names \['gripper'\] instead\)"),
    ({'name': NAMES[:6] + NAMES[:1]}, 'repeats joint names'),
    ({'name': [], 'position': []}, 'no joint names'),
    ({'velocity': []}, 'carries no velocities'),
])
def test_bad_joint_states_raise(kwargs, match):
    fields = {'name': NAMES, 'position': [0.0] * 7, 'velocity': [0.0] * 7, 'effort': []}
    fields.update(kwargs)
    msg = JointState(**fields)
    with pytest.raises(InvalidJointStateError, match=match):
        conversions.joint_state_arrays(msg, joint_names=NAMES)


def test_joint_state_effort_can_be_required():
    msg = JointState(name=NAMES, position=[0.0] * 7)
    with pytest.raises(InvalidJointStateError, match='carries no efforts'):
        conversions.joint_state_arrays(msg, require_velocity=False, require_effort=True)
    q, v, tau = conversions.joint_state_arrays(msg, require_velocity=False)
    assert q.shape == (7,) and v is None and tau is None
