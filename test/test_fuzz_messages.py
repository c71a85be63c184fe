"""Fuzz the message handlers: JointState, Demonstration, CostWeights, Scene.

Each handler is the ROS-free function a node calls on a message (moirl_ros.conversions,
DemonstrationLearner.add); it gets real rclpy message objects with NaN and infinities,
wrong lengths, empty and huge arrays, unicode and repeated names, negative and overflowing
times. It must return a valid value or raise the one named error its node catches, with a
message naming the field; never another exception, never a hang (fuzz_support). The cases
tried per handler are printed (pytest -s) and summed up at the end of the run.
"""

from __future__ import annotations

import functools
import math

from builtin_interfaces.msg import Duration
from fuzz_support import (any_float, any_text, Cases, float_list, fuzz_settings,
                          mostly_finite, vectors)
from geometry_msgs.msg import Point, Pose
from hypothesis import example, given, strategies as st
from moirl_msgs.msg import CostWeights, Demonstration, Scene
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory, validate_trajectory
from moirl_ros.core.errors import (InvalidJointStateError, MoirlError)
from moirl_ros.core.mpc import check_plannable
from moirl_ros.core.tasks import get_task
from moirl_ros.learning import DemonstrationLearner
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from shape_msgs.msg import SolidPrimitive
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

JOINTS = tuple(f'iiwa_joint_{i}' for i in range(1, 8))
#: The Kuka task's start (inside the limits, clear of its boxes).
START = (-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0)
#: Cases by default where one costs more than ~3 ms (DEFAULT_EXAMPLES elsewhere): a Scene
#: also builds the task (robot model, collision checks), a Demonstration has up to 40 knots.
SCENE_EXAMPLES = 1_000
DEMONSTRATION_EXAMPLES = 1_000
int32 = st.integers(-2 ** 31, 2 ** 31 - 1)
uint32 = st.integers(0, 2 ** 32 - 1)

joint_name = st.one_of(st.sampled_from(JOINTS), st.sampled_from(JOINTS), any_text)
#: Mostly the robot's joints (in order, shuffled, with one more or one less), else anything.
joint_names = st.one_of(
    st.just(list(JOINTS)), st.just(list(JOINTS)), st.permutations(JOINTS).map(list),
    st.lists(joint_name, max_size=10), st.just(list(JOINTS) + ['gripper']),
    st.just(list(JOINTS[:-1])), st.just(list(JOINTS) + [JOINTS[0]]))


# ------------------------------------------------------------------------------ JointState
@functools.lru_cache(maxsize=None)
def values_of(n: int):
    """Mostly n values, else none (allowed for velocity and effort) or any number."""
    exact = vectors(st.just(n))
    return st.one_of(exact, exact, st.just([]), float_list())


@st.composite
def joint_states(draw) -> JointState:
    names = draw(joint_names)
    values = values_of(len(names))
    msg = JointState(name=names, position=draw(values), velocity=draw(values),
                     effort=draw(values))
    msg.header.stamp.sec = draw(int32)
    msg.header.stamp.nanosec = draw(uint32)
    msg.header.frame_id = draw(any_text)
    return msg


def test_fuzz_joint_state(request):
    """joint_state_arrays as mpc_node calls it (velocities required) and demo_recorder."""
    cases = Cases('JointState: conversions.joint_state_arrays', request,
                  expect=InvalidJointStateError, words=('JointState',))

    @fuzz_settings()
    @given(msg=joint_states(), wanted=st.sampled_from([JOINTS, None, JOINTS[::-1]]),
           recorder=st.booleans())
    def run(msg, wanted, recorder):
        kwargs = {'require_velocity': False} if recorder else {}
        got, _ = cases.call(conversions.joint_state_arrays, msg, joint_names=wanted, **kwargs)
        # The recorder's stamp, outside its try: any header a JointState can carry converts.
        assert math.isfinite(conversions.time_to_seconds(msg.header.stamp))
        if got is not None:
            n = len(msg.name) if wanted is None else len(wanted)
            assert got.position.shape == (n,) and np.isfinite(got.position).all()
            for arr in (got.velocity, got.effort):
                assert arr is None or (arr.shape == (n,) and np.isfinite(arr).all())
            assert recorder or got.velocity is not None
    run()
    cases.report()


# ------------------------------------------------------------------------------ Scene
def box_pose(position, quaternion) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = position
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = quaternion
    return pose


#: The Kuka task's boxes: (name, centre, full edges).
KUKA_BOXES = (('pillar', (0.55, 0.0, 0.25), (0.12, 0.12, 0.5)),
              ('beam', (0.45, 0.0, 0.85), (0.3, 0.4, 0.06)),
              ('block', (0.75, 0.25, 0.35), (0.15, 0.15, 0.3)),
              ('shelf', (0.45, 0.4, 0.25), (0.2, 0.2, 0.1)))


def kuka_scene() -> Scene:
    """Return the Kuka task's scene as sim_node publishes it."""
    msg = Scene(robot_name='iiwa14', name='kuka', joint_names=list(JOINTS),
                start_positions=list(START), goal=Point(x=0.45, y=0.35, z=0.45))
    msg.header.frame_id = 'world'
    for name, centre, size in KUKA_BOXES:
        msg.obstacles.append(SolidPrimitive(type=SolidPrimitive.BOX, dimensions=list(size)))
        msg.obstacle_poses.append(box_pose(centre, (1.0, 0.0, 0.0, 0.0)))
        msg.obstacle_names.append(name)
    return msg


coordinate = st.one_of(st.floats(-1.5, 1.5), any_float)
position = st.tuples(coordinate, coordinate, coordinate)
quaternion = st.one_of(st.just((1.0, 0.0, 0.0, 0.0)), st.tuples(*[mostly_finite] * 4),
                       st.just((0.0, 0.0, 0.0, 0.0)), st.just((1e-300, 0.0, 0.0, 0.0)))
primitive_type = st.sampled_from([SolidPrimitive.BOX, SolidPrimitive.BOX, 0, 2, 3, 4, 255])
dimensions = st.one_of(st.lists(st.floats(0.01, 0.4), min_size=3, max_size=3),
                       float_list(max_size=5))
obstacle_name = st.one_of(st.sampled_from(['pillar', 'box_0']), any_text)
robot_name = st.one_of(st.sampled_from(['', 'iiwa', 'kuka', 'pr2']), any_text)
start_positions = st.one_of(vectors(st.just(7)), float_list())
scene_field = st.sampled_from(['robot_name', 'name', 'joint_names', 'start_positions', 'goal',
                               'frame_id', 'dimension', 'pose'])


@st.composite
def scenes(draw) -> Scene:
    """Return the Kuka scene with a few of its fields replaced, or of fuzzed obstacles."""
    msg = kuka_scene()
    if draw(st.booleans()):
        n = draw(st.integers(0, 6))
        msg.obstacles = [SolidPrimitive(type=draw(primitive_type), dimensions=draw(dimensions))
                         for _ in range(n)]
        poses = draw(st.integers(0, 6)) if draw(st.booleans()) else n
        msg.obstacle_poses = [box_pose(draw(position), draw(quaternion))
                              for _ in range(poses)]
        names = draw(st.integers(0, 6)) if draw(st.booleans()) else n
        msg.obstacle_names = [draw(obstacle_name) for _ in range(names)]
    for _ in range(draw(st.integers(0, 3))):
        field = draw(scene_field)
        if field == 'robot_name':
            msg.robot_name = draw(robot_name)
        elif field == 'name':
            msg.name = draw(any_text)
        elif field == 'joint_names':
            msg.joint_names = draw(joint_names)
        elif field == 'start_positions':
            msg.start_positions = draw(start_positions)
        elif field == 'goal':
            msg.goal = Point(x=draw(coordinate), y=draw(coordinate), z=draw(coordinate))
        elif field == 'frame_id':
            msg.header.frame_id = draw(any_text)
        elif msg.obstacles:
            i = draw(st.integers(0, len(msg.obstacles) - 1))
            if field == 'dimension':
                msg.obstacles[i].dimensions = draw(dimensions)
            elif i < len(msg.obstacle_poses):
                msg.obstacle_poses[i] = box_pose(draw(position), draw(quaternion))
    return msg


def test_fuzz_scene(request):
    """scene_from_msg (mpc_node) and task_from_scene_msg (demo_recorder, mpc_node, irl_node)."""
    spec_cases = Cases('Scene: conversions.scene_from_msg', request,
                       words=('scene', 'box', 'obstacle'))
    task_cases = Cases('Scene: conversions.task_from_scene_msg', request,
                       words=('scene', 'obstacle', 'goal', 'start', 'robot', 'box', 'joint'))

    @fuzz_settings(SCENE_EXAMPLES)
    @given(msg=scenes())
    @example(msg=kuka_scene())
    def run(msg):
        spec, _ = spec_cases.call(conversions.scene_from_msg, msg)
        if spec is not None:
            assert spec.start.shape == (len(spec.joint_names),)
            assert np.isfinite(spec.start).all()
            assert spec.goal is None or np.isfinite(spec.goal).all()
            for box in spec.boxes:
                assert (box.half_extents > 0).all() and np.isfinite(box.position).all()
        task, _ = task_cases.call(conversions.task_from_scene_msg, msg)
        assert task is None or spec is not None, 'a task of a scene scene_from_msg refuses'
        if task is not None:
            assert task.scene.start.shape == (task.nq,)
    run()
    spec_cases.report()
    task_cases.report()


# ------------------------------------------------------------------------------ CostWeights
@pytest.fixture(scope='module')
def kuka_ocp():
    """Return the Kuka task's problem at mpc_node's 20 knots (its weights_from_dict)."""
    task = get_task('kuka')
    return task.make_ocp(x0=task.x0, horizon=20, dt=task.duration_s / 20)


@functools.lru_cache(maxsize=None)
def feature_names_of(features: tuple[str, ...]):
    """Return the problem's feature names, in order or not, or fuzzed names among them."""
    return st.one_of(st.just(features), st.permutations(features),
                     st.lists(st.one_of(st.sampled_from(features), any_text), max_size=40))


@functools.lru_cache(maxsize=None)
def weight_values_of(n: int):
    """Mostly n weights (plausible, any, all zero), else any number of them."""
    return st.one_of(vectors(st.just(n)).map(lambda w: [abs(x) for x in w]),
                     vectors(st.just(n)), st.just([0.0] * n), st.just([-0.0] * n),
                     float_list())


duration_s = st.one_of(st.floats(0.0, 5.0), any_float)


@st.composite
def cost_weights(draw, features: tuple[str, ...]) -> CostWeights:
    names = list(draw(feature_names_of(features)))
    return CostWeights(feature_names=names, values=draw(weight_values_of(len(names))),
                       duration_s=draw(duration_s), iteration=draw(int32),
                       source=draw(any_text))


def test_fuzz_cost_weights(request, kuka_ocp):
    """mpc_node's path: weights_from_msg, check_plannable, then the problem's weights_from_dict."""
    cases = Cases('CostWeights: weights_from_msg + check_plannable + weights_from_dict',
                  request, words=('weight', 'duration_s', 'feature'))

    def handle(msg):
        weights = conversions.weights_from_msg(msg)
        check_plannable(list(weights.values()))
        return weights, kuka_ocp.weights_from_dict(weights)

    @fuzz_settings()
    @given(msg=cost_weights(kuka_ocp.feature_names))
    def run(msg):
        got, _ = cases.call(handle, msg)
        if got is not None:
            weights, w = got
            assert list(weights) == list(msg.feature_names)
            assert np.isfinite(w).all() and (w >= 0).all() and w.any()
            assert math.isfinite(msg.duration_s) and msg.duration_s >= 0
    run()
    cases.report()


# ------------------------------------------------------------------------------ Demonstration
def demonstration(knots: int, *, dt_ns: int = 10_000_000, seed: int = 0) -> Demonstration:
    """Return a Kuka demonstration at rest near the start, ``knots`` knots ``dt_ns`` apart."""
    rng = np.random.default_rng(seed)
    q = np.array(START) + rng.uniform(-0.01, 0.01, (knots, 7))
    points = [JointTrajectoryPoint(positions=q[k].tolist(), velocities=[0.0] * 7,
                                   effort=[0.0] * 7,
                                   time_from_start=Duration(sec=(k * dt_ns) // 10 ** 9,
                                                            nanosec=(k * dt_ns) % 10 ** 9))
              for k in range(knots)]
    return Demonstration(id=f'demo-{seed}', scene=kuka_scene(), joint_names=list(JOINTS),
                         trajectory=JointTrajectory(joint_names=list(JOINTS), points=points))


dt_ns = st.sampled_from([10_000_000, 10_000_000, 1, 0, 3_000_000_007])
demonstration_field = st.sampled_from(['id', 'joint_names', 'trajectory_joint_names',
                                       'scene_joint_names', 'positions', 'velocities', 'effort',
                                       'time', 'drop', 'value'])
maybe_joint_names = st.one_of(st.just([]), joint_names)
point_field = st.sampled_from(['positions', 'velocities', 'effort'])
point_values = float_list()


def with_times(msg: Demonstration, times_ns) -> Demonstration:
    """Return the demonstration with its knots at these times (ns)."""
    for point, t in zip(msg.trajectory.points, times_ns):
        point.time_from_start = Duration(sec=t // 10 ** 9, nanosec=t % 10 ** 9)
    return msg


@st.composite
def demonstrations(draw, *, max_knots: int = 14) -> Demonstration:
    """Return a demonstration of a few knots with some of its fields replaced."""
    knots = draw(st.integers(0, max_knots))
    msg = demonstration(knots, dt_ns=draw(dt_ns), seed=draw(st.integers(0, 3)))
    if draw(st.booleans()):
        msg.scene = draw(scenes())
    for _ in range(draw(st.integers(0, 4))):
        field = draw(demonstration_field)
        points = msg.trajectory.points
        if field == 'id':
            msg.id = draw(any_text)
        elif field == 'joint_names':
            msg.joint_names = draw(joint_names)
        elif field == 'trajectory_joint_names':
            msg.trajectory.joint_names = draw(maybe_joint_names)
        elif field == 'scene_joint_names':
            msg.scene.joint_names = draw(maybe_joint_names)
        elif field == 'drop' and points:
            del points[draw(st.integers(0, len(points) - 1))]
        elif points:
            point = points[draw(st.integers(0, len(points) - 1))]
            if field == 'time':
                point.time_from_start = Duration(sec=draw(int32), nanosec=draw(uint32))
            elif field == 'value':
                name = draw(point_field)
                values = list(getattr(point, name))
                if values:
                    values[draw(st.integers(0, len(values) - 1))] = draw(any_float)
                    setattr(point, name, values)
            else:
                setattr(point, field, draw(point_values))
    return msg


def test_fuzz_demonstration(request):
    """demonstration_from_msg: what irl_node, mpc_node (the guide) and moirl learn --bag read."""
    cases = Cases('Demonstration: conversions.demonstration_from_msg', request,
                  words=('demonstration',))

    @fuzz_settings(DEMONSTRATION_EXAMPLES)
    @given(msg=demonstrations(max_knots=40))
    @example(msg=demonstration(11))
    @example(msg=with_times(demonstration(3), [0, 0, 1]))  # dt 0.5 ns: was taken with dt 0
    def run(msg):
        got, _ = cases.call(conversions.demonstration_from_msg, msg)
        if got is not None:
            traj, names, scene = got
            n = len(names)
            assert isinstance(traj, Trajectory) and traj.horizon + 1 == len(msg.trajectory.points)
            validate_trajectory(traj, nx=2 * n, nu=n)  # the value is a valid demonstration
            assert scene is msg.scene
    run()
    cases.report()


LEARNER_EXAMPLES = 500


def test_fuzz_learner_add(request):
    """DemonstrationLearner.add, irl_node's handler: fewer cases, a valid one builds a problem.

    A demonstration it takes costs a problem build and a short OC solve (10,113 cases of at
    most 14 knots took 104 s of CPU, 478 of them taken), so the default is LEARNER_EXAMPLES
    cases; MOIRL_FUZZ_EXAMPLES raises it.
    """
    cases = Cases('Demonstration: DemonstrationLearner.add (irl_node)', request,
                  expect=MoirlError,
                  words=('demonstration', 'knot', 'id', 'scene', 'joint', 'dt', 'obstacle',
                         'goal', 'start', 'robot', 'box', 'state', 'control'))

    @fuzz_settings(LEARNER_EXAMPLES)
    @given(msg=demonstrations(max_knots=14), again=st.booleans())
    @example(msg=demonstration(10), again=True)
    def run(msg, again):
        learner = DemonstrationLearner(task='kuka', oc_max_iter=3, min_knots=3, max_knots=14)
        got, error = cases.call(learner.add, msg)
        if error is None:
            assert got is not None and learner.seen_ids == {msg.id}
            if again:  # the same again: a replay, taken once
                assert cases.call(learner.add, msg) == (None, None)
        else:
            assert learner.learner is None and not learner.seen_ids  # nothing changed
    run()
    cases.report()
