"""demo_recorder as a real process over real DDS: auto segmentation, service mode, bad input."""

import math
import os
import re
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import Pose
from moirl_msgs.msg import Demonstration, Scene
from moirl_ros.robots import load_robot
import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
from scipy.interpolate import CubicSpline
from sensor_msgs.msg import JointState
from shape_msgs.msg import SolidPrimitive
from std_srvs.srv import Trigger

RATE_HZ = 250.0
DT = 0.01
THRESHOLD = 0.05
STILL_TIME = 0.2
LATCHED = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


def recorder_argv(params_file):
    script = os.path.join(os.path.dirname(sys.executable), 'demo_recorder')
    argv = [script] if os.path.exists(script) else [sys.executable, '-m',
                                                    'moirl_ros.nodes.demo_recorder']
    return argv + ['--ros-args', '--params-file', str(params_file)]


def write_params(path, **params):
    lines = ['demo_recorder:', '  ros__parameters:']
    for name, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else repr(value)
        lines.append(f'    {name}: {text}')
    path.write_text('\n'.join(lines) + '\n')
    return path


def min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class Teacher:
    """The test's side: a Scene, a JointState stream (paced at 250 Hz), received demos."""

    def __init__(self, robot):
        self.robot = robot
        self.names = list(robot.joint_names)
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('recorder_teacher', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.scene_pub = self.node.create_publisher(Scene, '/moirl/scene', LATCHED)
        self.js_pub = self.node.create_publisher(JointState, '/joint_states', 100)
        self.demos = []
        self.demo_sub = self.node.create_subscription(
            Demonstration, '/moirl/demonstration', self.demos.append, LATCHED)
        self.k = 0  # global sample counter: stamps never go back across the test
        self.q = robot.q_home.copy()

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def spin(self, timeout=0.02):
        self.executor.spin_once(timeout_sec=timeout)

    def publish_scene(self):
        scene = Scene(robot_name='iiwa14', name='kuka_test', joint_names=self.names,
                      start_positions=self.q.tolist())
        scene.header.frame_id = 'world'
        scene.goal.x, scene.goal.y, scene.goal.z = 0.5, 0.1, 0.5
        self.scene_pub.publish(scene)

    def wait_for_recorder(self):
        wait_for(lambda: (self.js_pub.get_subscription_count() > 0
                          and self.scene_pub.get_subscription_count() > 0
                          and self.demo_sub.get_publisher_count() > 0),
                 timeout=DISCOVERY_TIMEOUT_S, what='demo_recorder to match the test topics',
                 spin=self.spin)

    def stamp(self, k):
        return 1000.0 + k / RATE_HZ

    def joint_state(self, q, *, stamp=None, names=None):
        """Return a JointState without velocities or efforts, joints in REVERSED order."""
        msg = JointState(name=(names or self.names)[::-1], position=list(q[::-1]))
        t = self.stamp(self.k) if stamp is None else stamp
        msg.header.stamp.sec = int(t)
        msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
        return msg

    def stream(self, positions, *, bad=None):
        """Publish one sample per row at 250 Hz; returns their stamps (s). bad: {row: msg}."""
        start = time.monotonic()
        stamps = []
        for i, q in enumerate(positions):
            if bad and i in bad:
                self.js_pub.publish(bad[i])
            else:
                self.js_pub.publish(self.joint_state(q))
                stamps.append(self.stamp(self.k))
                self.q = np.array(q)
            self.k += 1
            deadline = start + (i + 1) / RATE_HZ  # pacing, not synchronisation
            while (now := time.monotonic()) < deadline:
                self.spin(deadline - now)
        return np.array(stamps)

    def still_move_still(self, *, still=0.3, move=0.8, tail=0.35, delta=None):
        """Rows of a still-move-still motion from the current position."""
        delta = np.linspace(0.3, -0.2, len(self.names)) if delta is None else delta
        n_move = int(round(move * RATE_HZ))
        s = np.r_[np.zeros(int(round(still * RATE_HZ))), np.arange(n_move) / n_move,
                  np.ones(int(round(tail * RATE_HZ)))]
        return self.q + np.outer(min_jerk(s), delta)

    def wait_for_demos(self, count, what):
        wait_for(lambda: len(self.demos) >= count, timeout=DISCOVERY_TIMEOUT_S, what=what,
                 spin=self.spin)


def expected_segment(stamps, q):
    """Return the motion's ends: where the speed of the exact positions crosses THRESHOLD."""
    spline = CubicSpline(stamps, q, axis=0)
    grid = np.arange(stamps[0], stamps[-1], 1e-4)
    moving = grid[np.abs(spline(grid, 1)).max(axis=1) > THRESHOLD]
    return moving[0], moving[-1]


def check_demonstration(msg, robot, *, t0, t1, q_of_t, exact_ends=False):
    """Knots 0..T at DT over [t0, t1], positions on the motion, RNEA efforts, scene.

    The trajectory's header stamp is knot 0's time: t0 itself with exact_ends (a recording
    between ~/start and ~/stop), else within a sample of it (where the smoothed speed
    crosses the threshold).
    """
    n = robot.nq
    start = msg.trajectory.header.stamp.sec + 1e-9 * msg.trajectory.header.stamp.nanosec
    points = msg.trajectory.points
    knots = len(points)
    if exact_ends:
        assert start == pytest.approx(t0, abs=1e-9)
        assert knots == int(math.floor((t1 - t0) / DT + 1e-9)) + 1
    else:
        assert abs(start - t0) < 1.5 / RATE_HZ
        assert abs(start + (knots - 1) * DT - t1) < DT + 1.5 / RATE_HZ
    assert [p.time_from_start.sec * 10**9 + p.time_from_start.nanosec for p in points] \
        == [k * 10_000_000 for k in range(knots)]
    assert list(msg.joint_names) == list(robot.joint_names)  # reordered from the stream's
    assert msg.scene.name == 'kuka_test' and msg.scene.robot_name == 'iiwa14'
    q = np.array([p.positions for p in points])
    v = np.array([p.velocities for p in points])
    tau = np.array([p.effort for p in points])
    assert q.shape == v.shape == tau.shape == (knots, n)
    assert np.isfinite(v).all() and np.isfinite(tau).all()
    # Smoothed, not interpolated: exact samples are met to a small fraction of a degree.
    np.testing.assert_allclose(q, q_of_t(start + DT * np.arange(knots)), atol=1e-4)
    assert np.abs(v).max() > 0.3  # the motion is there, not zeros
    data = robot.model.createData()
    for k in range(knots - 1):
        expected = pin.rnea(robot.model, data, q[k], v[k], (v[k + 1] - v[k]) / DT)
        np.testing.assert_allclose(tau[k], expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tau[-1], tau[-2])


@pytest.fixture(scope='module')
def robot():
    return load_robot('iiwa14')


@pytest.fixture
def teacher(robot):
    t = Teacher(robot)
    yield t
    t.close()


def test_auto_mode_segments_motions_and_survives_bad_input(tmp_path, teacher, robot):
    params = write_params(tmp_path / 'recorder.yaml', mode='auto', dt=DT,
                          velocity_threshold=THRESHOLD, still_time=STILL_TIME, id_prefix='test')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log) as proc:
        teacher.publish_scene()
        teacher.wait_for_recorder()

        # 1: a good demonstration.
        rows = teacher.still_move_still()
        stamps = teacher.stream(rows)
        teacher.wait_for_demos(1, 'the first demonstration')
        t0, t1 = expected_segment(stamps, rows)
        first = teacher.demos[0]
        assert first.id == 'test-0001'
        # Knots fall between samples (every 2.5 rows): compare with a spline of the samples.
        check_demonstration(first, robot, t0=t0, t1=t1,
                            q_of_t=CubicSpline(stamps, rows, axis=0))

        # A scene naming the robot's joints in another order is ignored (its start would be
        # misread); the recorder keeps the scene it has.
        q = teacher.q
        shuffled = Scene(robot_name='iiwa14', name='kuka_shuffled',
                         joint_names=teacher.names[::-1], start_positions=q[::-1].tolist())
        teacher.scene_pub.publish(shuffled)
        # So is a malformed one (a negative box size, a goal at infinity): a demonstration
        # carries its scene, and the learner would reject it there.
        broken = Scene(robot_name='iiwa14', name='kuka_broken', joint_names=teacher.names,
                       start_positions=q.tolist(),
                       obstacles=[SolidPrimitive(type=SolidPrimitive.BOX,
                                                 dimensions=[0.1, -0.2, 0.1])],
                       obstacle_poses=[Pose()], obstacle_names=['pillar'])
        broken.goal.x, broken.goal.y, broken.goal.z = float('inf'), 0.1, 0.5
        # One at a time: the latched writer keeps only the newest scene.
        wait_for(lambda: "Scene 'kuka_shuffled' ignored" in log.read_text(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the shuffled scene to be ignored',
                 spin=teacher.spin)
        teacher.scene_pub.publish(broken)
        wait_for(lambda: "Scene 'kuka_broken' ignored" in log.read_text(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the broken scene to be ignored',
                 spin=teacher.spin)
        # And an empty one: no start for the robot (robot_name, iiwa14, fills in its robot).
        teacher.scene_pub.publish(Scene(name='kuka_empty'))
        wait_for(lambda: "Scene 'kuka_empty' ignored" in log.read_text(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the empty scene to be ignored',
                 spin=teacher.spin)
        # 2: malformed samples while still: each rejected and logged, the node keeps going.
        nan = teacher.joint_state(np.r_[q[:-1], np.nan])
        short = teacher.joint_state(q)
        short.position = short.position[:-1]
        unknown = teacher.joint_state(q, names=teacher.names[:-1] + ['gripper_joint'])
        backwards = teacher.joint_state(q, stamp=teacher.stamp(0))
        repeated = teacher.joint_state(q, stamp=teacher.stamp(teacher.k - 1))  # not an error
        still = np.repeat(q[None], int(0.3 * RATE_HZ), axis=0)
        unstamped = teacher.joint_state(q, stamp=0.0)
        teacher.stream(still, bad={0: repeated, 10: nan, 20: short, 30: unknown, 40: backwards,
                                   50: JointState(), 60: unstamped})
        # 3: a blip of motion too short to be a demonstration (4 mrad in 24 ms: faster than
        # the threshold for about 5 samples): rejected with its reason.
        blip = still[-1] + 0.004 * min_jerk(np.arange(1, 7) / 6.0)[:, None]
        teacher.stream(np.vstack([blip, np.repeat(blip[-1:], int(0.3 * RATE_HZ), axis=0)]))
        # 4: a later good demonstration still arrives, with a NaN sample inside its motion
        # (dropped; the recording goes on), and the first one is still there for late joiners.
        rows = teacher.still_move_still(delta=np.linspace(-0.2, 0.25, 7))
        mid = len(rows) // 2
        nan_mid = teacher.joint_state(np.full(7, np.nan))
        stamps = teacher.stream(rows, bad={mid: nan_mid})
        teacher.wait_for_demos(2, 'the second demonstration')
        kept = np.r_[np.arange(mid), np.arange(mid + 1, len(rows))]
        t0, t1 = expected_segment(stamps, rows[kept])
        second = teacher.demos[1]
        assert second.id == 'test-0002' and second.scene.name == 'kuka_test'
        check_demonstration(second, robot, t0=t0, t1=t1,
                            q_of_t=CubicSpline(stamps, rows[kept], axis=0))
        assert proc.poll() is None

        late = []
        late_sub = teacher.node.create_subscription(Demonstration, '/moirl/demonstration',
                                                    late.append, LATCHED)
        wait_for(lambda: len(late) >= 2, timeout=DISCOVERY_TIMEOUT_S,
                 what='a late subscriber to get both demonstrations', spin=teacher.spin)
        assert [d.id for d in late] == ['test-0001', 'test-0002']
        teacher.node.destroy_subscription(late_sub)

        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    text = log.read_text()
    rejected = [line for line in text.splitlines() if 'rejected JointState' in line]
    assert any('NaN' in line for line in rejected), text
    assert any('7 names but 6 position values' in line for line in rejected), text
    assert any("missing ['iiwa_joint_7'] (it names ['gripper_joint'] instead)" in line
               for line in rejected), text
    assert any('(4 rejected so far): stamp 1000.000000 s goes back in time' in line
               for line in rejected), text
    assert any('(5 rejected so far): JointState has no joint names' in line
               for line in rejected), text
    assert any('(6 rejected so far): JointState header.stamp is zero' in line
               for line in rejected), text
    assert len(rejected) == 7, text  # the repeated sample is not one
    assert re.search(r'demonstration rejected, .* holds \d samples; at least 10 are needed',
                     text), text
    assert len(re.findall(r'published test-000\d', text)) == 2, text
    assert ("Scene 'kuka_broken' ignored: scene 'kuka_broken' obstacle 0 ('pillar'): "
            'dimensions must be 3 positive numbers, got [0.1, -0.2, 0.1]') in text, text
    assert ("Scene 'kuka_empty' ignored: start has 0 values, robot 'iiwa14' has 7 joints"
            in text), text
    assert ("Scene 'kuka_shuffled' ignored: scene 'kuka_shuffled': joint names "
            "['iiwa_joint_7', " in text
            and "are not those of robot 'iiwa14' in its order" in text), text


def test_service_mode_trims_the_rest_around_the_motion(tmp_path, teacher, robot):
    """A take between ~/start and ~/stop is its motion: the rest before and after is cut."""
    params = write_params(tmp_path / 'recorder.yaml', mode='service', dt=DT, id_prefix='trim')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log):
        start = teacher.node.create_client(Trigger, '/demo_recorder/start')
        stop = teacher.node.create_client(Trigger, '/demo_recorder/stop')

        def call(client):
            future = client.call_async(Trigger.Request())
            wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what=f'{client.srv_name}',
                     spin=teacher.spin)
            return future.result()

        teacher.wait_for_recorder()
        teacher.publish_scene()
        wait_for(lambda: start.service_is_ready() and stop.service_is_ready(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder services', spin=teacher.spin)
        n_demos = len(teacher.demos)
        # Held still throughout: no motion, said so.
        assert call(start).success
        teacher.stream(teacher.q + np.zeros((40, len(teacher.names))))
        wait_for(lambda: 'already recording (40 samples)' in call(start).message,
                 timeout=DISCOVERY_TIMEOUT_S, what='40 samples recorded')
        response = call(stop)
        assert not response.success and 'no motion' in response.message, response.message
        # Still, move, still: the take starts and ends with the motion.
        assert call(start).success
        rows = teacher.still_move_still(still=0.3, move=0.5, tail=0.3)
        stamps = teacher.stream(rows)
        wait_for(lambda: f'already recording ({len(rows)} samples)' in call(start).message,
                 timeout=DISCOVERY_TIMEOUT_S, what='the take recorded')
        assert call(stop).success
        teacher.wait_for_demos(n_demos + 1, 'the trimmed take')
        t0, t1 = expected_segment(stamps, rows)
        check_demonstration(teacher.demos[-1], robot, t0=t0, t1=t1,
                            q_of_t=CubicSpline(stamps, rows, axis=0))


def test_service_mode_records_between_start_and_stop_and_bags_it(tmp_path, teacher, robot):
    bag = tmp_path / 'demos_bag'
    params = write_params(tmp_path / 'recorder.yaml', mode='service', dt=DT, id_prefix='svc',
                          bag_path=str(bag), max_demonstrations=1, trim_rest=False)
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log) as proc:
        start = teacher.node.create_client(Trigger, '/demo_recorder/start')
        stop = teacher.node.create_client(Trigger, '/demo_recorder/stop')

        def call(client):
            future = client.call_async(Trigger.Request())
            wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what=f'{client.srv_name}',
                     spin=teacher.spin)
            return future.result()

        teacher.wait_for_recorder()  # the scene comes later: the recording waits for it
        wait_for(lambda: start.service_is_ready() and stop.service_is_ready(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder services', spin=teacher.spin)
        assert not call(stop).success  # nothing to stop

        def wait_until_recorded(count):
            # ~/start while recording answers with the number of samples recorded so far:
            # that, not a sleep, says every sample published has been taken in.
            wait_for(lambda: f'already recording ({count} samples)' in call(start).message,
                     timeout=DISCOVERY_TIMEOUT_S, what=f'the recorder to hold {count} samples')

        # A 3-sample demonstration is rejected, with the reason in the response.
        assert call(start).success
        teacher.stream(teacher.q + np.outer([0.01, 0.02, 0.03], np.ones(7)))
        wait_until_recorded(3)
        response = call(stop)
        assert not response.success
        assert 'recording has 3 samples; at least 10 are needed' in response.message
        # A real one: everything between ~/start and ~/stop, whatever the motion. Recorded
        # before any scene arrived, it is held until one does.
        assert call(start).success
        rows = teacher.still_move_still(still=0.1, move=0.5, tail=0.1)
        stamps = teacher.stream(rows)
        wait_until_recorded(len(rows))
        response = call(stop)
        assert response.success and 'held: no scene' in response.message, response.message
        assert f'{len(rows)} samples' in response.message
        assert teacher.demos == []
        teacher.publish_scene()
        teacher.wait_for_demos(1, 'the demonstration of ~/start .. ~/stop')
        demo = teacher.demos[0]
        assert demo.id == 'svc-0001'
        check_demonstration(demo, robot, t0=stamps[0], t1=stamps[-1],
                            q_of_t=CubicSpline(stamps, rows, axis=0), exact_ends=True)
        # max_demonstrations 1: the take is complete, and ~/start says so.
        response = call(start)
        assert not response.success and response.message == (
            'the take is complete: 1 demonstration(s) published (parameter max_demonstrations)')
        assert 'take complete: 1 demonstration(s) published' in log.read_text()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0, log.read_text()

    from moirl_ros import conversions
    from moirl_ros.bags import DEMONSTRATION_TOPIC, open_bag, read_demonstrations
    with open_bag(bag) as reader:
        counts = {name: topic.count for name, topic in reader.topics.items()}
        joint_states = [m.message for m in reader.messages(topics=['/joint_states'])]
    assert counts == {'/joint_states': len(rows), '/moirl/scene': 1, DEMONSTRATION_TOPIC: 1}
    np.testing.assert_array_equal([js.position[::-1] for js in joint_states], rows)
    (stored,) = read_demonstrations(bag)
    traj, names, scene = conversions.demonstration_from_msg(stored)
    assert stored.id == 'svc-0001' and scene.name == 'kuka_test'
    assert traj.horizon + 1 == len(demo.trajectory.points)
    np.testing.assert_array_equal(traj.xs[:, :7], [p.positions for p in demo.trajectory.points])


def test_help_and_bad_parameters(tmp_path):
    argv = recorder_argv(tmp_path / 'unused.yaml')[:-3]
    done = subprocess.run(argv + ['--help'], capture_output=True, text=True, timeout=30)
    assert done.returncode == 0 and 'velocity_threshold' in done.stdout
    params = write_params(tmp_path / 'bad.yaml', mode='sometimes')
    done = subprocess.run(argv + ['--ros-args', '--params-file', str(params)],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert "mode must be one of ('auto', 'service'), got 'sometimes'" in done.stderr
    params = write_params(tmp_path / 'bad_max.yaml', max_demonstrations=-1)
    done = subprocess.run(argv + ['--ros-args', '--params-file', str(params)],
                          capture_output=True, text=True, timeout=30)
    assert done.returncode == 2, done.stderr
    assert 'parameter max_demonstrations must be >= 0 (0 = no limit), got -1' in done.stderr
    # Every range check names the parameter, the requirement and the value, one way.
    for i, (values, words) in enumerate((
            ({'mode': 'sometimes'},
             "parameter mode must be one of ('auto', 'service'), got 'sometimes'"),
            ({'still_time': -1.0}, 'parameter still_time must be a positive number, got -1.0'),
            ({'dt': 0.01, 'max_gap': 1e-6}, 'parameter max_gap must be at least dt / 100 '
                                            '(0.0001 s), got 1e-06'),
            ({'id_prefix': 'a b'}, "parameter id_prefix must be letters, digits, '_', '.' and "
                                   "'-' only, got 'a b'"))):
        params = write_params(tmp_path / f'bad_{i}.yaml', **values)
        done = subprocess.run(argv + ['--ros-args', '--params-file', str(params)],
                              capture_output=True, text=True, timeout=30)
        assert done.returncode == 2 and words in done.stderr, done.stderr


def test_ctrl_c_mid_recording_says_the_take_is_discarded(tmp_path, teacher):
    params = write_params(tmp_path / 'recorder.yaml', mode='service', dt=DT, id_prefix='cut')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log) as proc:
        start = teacher.node.create_client(Trigger, '/demo_recorder/start')
        teacher.publish_scene()
        teacher.wait_for_recorder()
        wait_for(start.service_is_ready, timeout=DISCOVERY_TIMEOUT_S, what='~/start',
                 spin=teacher.spin)

        def call():
            future = start.call_async(Trigger.Request())
            wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what='~/start',
                     spin=teacher.spin)
            return future.result()

        assert call().success
        rows = teacher.still_move_still(still=0.0, tail=0.0, move=0.4)
        teacher.stream(rows)
        wait_for(lambda: f'already recording ({len(rows)} samples)' in call().message,
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder to hold the samples')
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    text = log.read_text()
    assert re.search(r'stopping: the recording in progress \(0\.\d\d s\) is discarded, '
                     r'unfinished', text), text
    assert teacher.demos == []


def test_auto_mode_after_the_stream_restarts_records_only_a_motion_it_saw_start(
        tmp_path, teacher):
    """After the stream restarts, auto mode records only a motion it saw start.

    The simulation restarts (32 s without joint states) and the recorder's first new sample is
    already moving: that motion is named and not recorded (it used to be rejected later as 'a
    gap of 32 s between samples 0 and 1'); the next whole motion is.
    """
    params = write_params(tmp_path / 'recorder.yaml', mode='auto', dt=DT,
                          velocity_threshold=THRESHOLD, still_time=STILL_TIME, id_prefix='rs')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log):
        teacher.publish_scene()
        teacher.wait_for_recorder()
        teacher.stream(np.repeat(teacher.q[None], int(0.4 * RATE_HZ), axis=0))  # armed
        teacher.k += int(32 * RATE_HZ)
        rows = teacher.still_move_still(still=0.0)
        teacher.stream(rows[int(0.2 * RATE_HZ):])                 # joined mid-motion
        wait_for(lambda: 'motion not recorded: no joint state for 32.' in log.read_text(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the interrupted motion to be named',
                 spin=teacher.spin)
        assert 'its start was not seen' in log.read_text()
        rows = teacher.still_move_still()
        stamps = teacher.stream(rows)
        teacher.wait_for_demos(1, 'the next demonstration')
        assert [d.id for d in teacher.demos] == ['rs-0001']
        t0, t1 = expected_segment(stamps, rows)
        check_demonstration(teacher.demos[0], teacher.robot, t0=t0, t1=t1,
                            q_of_t=CubicSpline(stamps, rows, axis=0))
    assert 'rejected' not in log.read_text(), log.read_text()


def test_a_take_outside_the_joint_limits_is_published_with_a_warning(tmp_path, teacher):
    """An encoder glitch (joint 1 past its limit) is published with a warning.

    It is bagged and published, as the arm moved, with a warning that irl_node refuses it,
    where the teacher watches the recorder.
    """
    params = write_params(tmp_path / 'recorder.yaml', mode='service', dt=DT, id_prefix='lim')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log):
        start = teacher.node.create_client(Trigger, '/demo_recorder/start')
        stop = teacher.node.create_client(Trigger, '/demo_recorder/stop')
        teacher.wait_for_recorder()
        teacher.publish_scene()
        wait_for(lambda: start.service_is_ready() and stop.service_is_ready(),
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder services', spin=teacher.spin)

        def call(client):
            future = client.call_async(Trigger.Request())
            wait_for(future.done, timeout=DISCOVERY_TIMEOUT_S, what=client.srv_name,
                     spin=teacher.spin)
            return future.result()

        assert call(start).success
        rows = teacher.still_move_still(still=0.1, move=0.5, tail=0.1)
        rows[len(rows) // 2:, 0] = 3.2            # iiwa_joint_1's limit is 2.967 rad
        teacher.stream(rows)
        wait_for(lambda: f'already recording ({len(rows)} samples)' in call(start).message,
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder to hold the take')
        assert call(stop).success
        teacher.wait_for_demos(1, 'the demonstration')
    text = log.read_text()
    assert 'lim-0001: demonstration leaves the joint limits by more than 0.05 rad' in text, text
    # The knots resample the step (a spline's overshoot), so the value is not 3.2 itself.
    assert re.search(r'iiwa_joint_1 3\.\d+ rad not in \[-2\.967, 2\.967\]; irl_node rejects it',
                     text), text


def publish_take(teacher, samples, *, start):
    """Publish takes.StreamSample messages at their true times (from ``start``, monotonic)."""
    t_first = samples[0].time
    for s in samples:
        deadline = start + (s.time - t_first)
        while (now := time.monotonic()) < deadline:
            teacher.spin(deadline - now)
        msg = JointState(name=list(s.names), position=s.position.tolist(),
                         velocity=s.velocity.tolist(), effort=s.effort.tolist())
        msg.header.stamp.sec = int(s.stamp)
        msg.header.stamp.nanosec = int(round((s.stamp - int(s.stamp)) * 1e9))
        teacher.js_pub.publish(msg)


def test_a_noisy_jittered_positions_only_stream_gives_one_demonstration_near_the_truth(
        tmp_path, teacher, robot):
    """A driver's stream gives one demonstration, every feature within 10 % of the truth.

    500 Hz, 2 ms stamp jitter, 2e-4 rad noise, drops, repeats, names shuffled, a gripper
    joint, positions only.
    """
    from moirl_ros.core import takes
    from moirl_ros.core.tasks import get_task
    kuka = get_task('kuka')
    rng = np.random.default_rng(11)
    truth = takes.expert_take(kuka, rng=rng)
    spec = takes.StreamSpec(rate_hz=500.0, jitter_s=2e-3, noise_rad=2e-4, drop_fraction=0.05,
                            duplicate_fraction=0.02, extra_joints=('gripper_finger_joint',),
                            shuffle_names=True, rest_before_s=0.6, rest_after_s=0.6)
    t_start = 2000.0
    samples = takes.sample_stream(truth, robot.joint_names, spec, rng, t_start=t_start)
    assert any(b.stamp < a.stamp for a, b in zip(samples, samples[1:]))   # out of order
    params = write_params(tmp_path / 'recorder.yaml', mode='auto', dt=DT, id_prefix='real')
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log) as proc:
        teacher.publish_scene()
        teacher.wait_for_recorder()
        publish_take(teacher, samples, start=time.monotonic() + 0.05)
        teacher.wait_for_demos(1, 'the demonstration of the take')
        # Names without positions, a NaN, another sample under the last one's stamp, a stamp
        # far back: dropped; what was published stays.
        bad = [JointState(name=list(robot.joint_names)),
               teacher.joint_state(np.r_[teacher.q[:-1], np.nan], stamp=t_start + 10.0),
               teacher.joint_state(teacher.q + 0.1, stamp=samples[-1].stamp),
               teacher.joint_state(teacher.q, stamp=t_start + 1.0)]
        for msg in bad:
            teacher.js_pub.publish(msg)
        wait_for(lambda: 'goes back in time' in log.read_text(), timeout=DISCOVERY_TIMEOUT_S,
                 what='the late sample to be rejected', spin=teacher.spin)
        assert proc.poll() is None
    text = log.read_text()
    assert len(teacher.demos) == 1 and 'published real-0001' in text, text
    assert '7 names but 0 position values' in text and 'NaN' in text, text
    assert "repeats an earlier sample's with other positions" in text, text
    # The teacher's cue came before the take was recorded.
    assert text.index('ready to record: the arm has been still for 0.25 s') \
        < text.index('published real-0001'), text
    demo = teacher.demos[0]
    traj, names, _ = conversions_demo(demo)
    start = demo.trajectory.header.stamp.sec + 1e-9 * demo.trajectory.header.stamp.nanosec
    true = takes.truth_trajectory(truth, robot.model, t0=start - t_start, dt=DT,
                                  horizon=traj.horizon)
    error = takes.feature_error(kuka, traj, true)
    assert error.worst < 0.10, dict(zip(error.names, error.errors.round(3)))
    # Cut where the true speed crosses the threshold (to within a knot), not in the rest.
    grid = np.arange(0.0, truth.duration, 1e-3)
    moving = grid[np.abs(truth.v(grid)).max(axis=1) > THRESHOLD]
    assert abs(start - t_start - moving[0]) < DT
    assert abs(start + traj.horizon * DT - t_start - moving[-1]) < 2 * DT


def conversions_demo(msg):
    from moirl_ros import conversions
    return conversions.demonstration_from_msg(msg)


def test_a_stream_that_never_rests_is_never_silent(tmp_path, teacher):
    params = write_params(tmp_path / 'recorder.yaml', mode='auto', dt=DT, id_prefix='busy',
                          status_period=0.5)
    log = tmp_path / 'recorder.log'
    with process(recorder_argv(params), log_path=log):
        teacher.publish_scene()
        teacher.wait_for_recorder()
        t = np.arange(int(1.5 * RATE_HZ)) / RATE_HZ
        teacher.stream(teacher.q + 0.2 * np.sin(3.0 * t)[:, None])     # a 0.6 rad/s sway
        wait_for(lambda: 'no motion segmented' in log.read_text(), timeout=DISCOVERY_TIMEOUT_S,
                 what='the recorder to say why nothing is cut', spin=teacher.spin)
    line = next(x for x in log.read_text().splitlines() if 'no motion segmented' in x)
    assert re.search(r'for \d+\.\d s the arm has not been still for still_time \(0\.25 s\)', line)
    assert re.search(r'speed 0\.\d+ rad/s, threshold 0\.050 rad/s; position noise', line), line
    assert teacher.demos == [] and 'ready to record' not in log.read_text()
