"""demo_recorder: records demonstrations from a JointState stream.

Subscribes sensor_msgs/JointState (``joint_states_topic``) and the scene on ``/moirl/scene``
(moirl_msgs/Scene, transient_local). It records either between the ``~/start`` and
``~/stop`` services (std_srvs/Trigger, ``mode: service``) or one motion at a time, cut out
of the stream when the arm starts and stops moving (``mode: auto``: the expert's arm is
still, moves, and is still again; the threshold stays above the stream's measured noise).
Samples are put back in stamp order within ``reorder_window``. Each recording is validated,
estimated on the optimal control time step ``dt`` (positions smoothed as the stream's noise
and jitter ask, velocities their derivative, efforts measured or by Pinocchio RNEA; see
docs/recording.md) and published with the latest scene as moirl_msgs/Demonstration on
``/moirl/demonstration``, its trajectory's header stamped with the time of knot 0. A
malformed JointState is rejected and logged (rate-limited per kind of problem); a recording
that fails validation is rejected with its reason. Neither stops the node nor touches what
was published before. While no motion can be cut (the arm never rests, or never stops), the
node says why every ``status_period`` seconds.
"""

from __future__ import annotations

import argparse
import datetime
import re
import sys

from moirl_msgs.msg import Demonstration, Scene
from moirl_ros import conversions
from moirl_ros.core import recording
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidOptionsError, MoirlError, RecordingInterruptedError)
from moirl_ros.core.tasks.kuka import demonstration_limit_problem
from moirl_ros.nodes.parameters import (check_parameter, check_positive,
                                        check_timer_period, check_topic_parameter,
                                        check_topic_types, declare_parameters)
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED
from moirl_ros.nodes.rejections import RejectionLog
from moirl_ros.nodes.runner import run_node
from moirl_ros.robots import load_robot
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

NODE_NAME = 'demo_recorder'
SCENE_TOPIC = '/moirl/scene'
DEMONSTRATION_TOPIC = '/moirl/demonstration'
MODES = ('auto', 'service')

#: name: (default, description). Declared in this order; also the --help text and README.
PARAMETERS = {
    'mode': ('auto', "'auto': segment each motion (still, move, still); "
                     "'service': record between ~/start and ~/stop"),
    'joint_states_topic': ('/joint_states', 'sensor_msgs/JointState topic to record'),
    'dt': (0.01, 'time step (s) of the demonstration: the optimal control time step'),
    'robot_name': ('iiwa14', 'robot for joint names and RNEA when the Scene names none'),
    'velocity_threshold': (0.05, 'auto mode: joint speed (rad/s) above which the arm moves '
                                 '(raised above the speed the measured noise makes)'),
    'still_time': (0.25, 'auto mode: time (s) below the threshold that ends a motion'),
    'speed_window': (recording.SPEED_WINDOW_S, 'auto mode: length (s) of the local linear fit '
                                               'that measures the speed'),
    'min_samples': (10, 'fewest JointState samples a demonstration may have (>= 4)'),
    'max_gap': (0.1, 'largest time (s) between samples of a demonstration (lost samples)'),
    'max_duration': (60.0, 'longest recording (s); a longer one is discarded'),
    'effort_source': ('auto', "'auto': measured efforts if every sample has them, else RNEA; "
                              "'rnea': always RNEA; 'measured': require measured efforts"),
    'use_receive_time': (False, 'stamp samples with the arrival time instead of header.stamp'),
    'reorder_window': (0.01, 'samples up to this much (s) older than the newest are put back '
                             'in stamp order; older ones are dropped (0: stamps must increase)'),
    'estimator': ('smoothing', "'smoothing': a spline smoothed as the noise asks; "
                               "'interpolate': exact interpolation, for clean streams"),
    'status_period': (5.0, 'seconds between the lines that say why no motion is cut'),
    'trim_rest': (True, 'service mode: a take loses the rest before and after its motion '
                        '(smoothing only; false keeps everything between ~/start and ~/stop)'),
    'id_prefix': ('', "demonstration ids are '<id_prefix>-0001', ...; '' = "
                      "'demo-<UTC start time>', unique across recorder runs"),
    'bag_path': ('', "rosbag2 directory to record accepted demonstrations to; '' = off"),
    'max_demonstrations': (0, 'stop recording after this many published demonstrations '
                              '(0 = no limit; 1 for a single teaching take)'),
}

#: The scene is latched state (the sim publishes it once, transient_local): only the latest.
SCENE_QOS = LATCHED
#: Reliable like the usual /joint_states publishers; 100 samples (0.4 s at 250 Hz) absorb a
#: callback stalled by processing a finished demonstration without losing samples.
JOINT_STATE_QOS = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
#: Seconds between two log lines about the same kind of rejected JointState.
REJECT_LOG_PERIOD_S = 2.0
#: The first words of the line logged when the arm has been still long enough to record.
READY = 'ready to record'
#: Consecutive samples with stamps going backwards after which the source's clock is taken
#: to have restarted (e.g. a restarted simulator) and recording starts over.
CLOCK_RESTART_SAMPLES = 50


class DemoRecorder(Node):
    """Records demonstrations from joint states and publishes them with their scene."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_parameters(self, PARAMETERS)
        self._check_parameters(p)
        check_topic_types(self, {'joint_states_topic': (p['joint_states_topic'], JointState)},
                          {DEMONSTRATION_TOPIC: Demonstration, SCENE_TOPIC: Scene})
        self._mode = p['mode']
        self._dt = float(p['dt'])
        self._min_samples = int(p['min_samples'])
        self._max_gap = float(p['max_gap'])
        self._max_duration = float(p['max_duration'])
        self._effort_source = p['effort_source']
        self._use_receive_time = bool(p['use_receive_time'])
        self._default_robot = p['robot_name']
        self._id_prefix = p['id_prefix'] or 'demo-' + datetime.datetime.now(
            datetime.timezone.utc).strftime('%Y%m%dT%H%M%S')
        self._robot = load_robot(self._default_robot)  # fails early on a bad name
        self._joint_names = tuple(self._robot.joint_names)

        self._scene: Scene | None = None
        self._pending: list[tuple[tuple[str, ...], recording.Samples, str]] = []
        self._segmenter = recording.MotionSegmenter(
            velocity_threshold=float(p['velocity_threshold']), still_time=float(p['still_time']),
            max_gap=self._max_gap, speed_window=float(p['speed_window']))
        self._estimator = p['estimator']
        self._trim_rest = p['trim_rest'] and self._mode == 'service'
        self._order = recording.StampOrder(float(p['reorder_window']))
        self._buffer = recording.SampleBuffer()
        self._recording = False  # service mode: between ~/start and ~/stop
        self._backwards = 0
        self._status_period = float(p['status_period'])
        self._samples_seen = 0
        self._rejections = RejectionLog(self.get_logger().warning, what='JointState',
                                        period_s=REJECT_LOG_PERIOD_S)
        self._n_published = 0

        self._pub = self.create_publisher(Demonstration, DEMONSTRATION_TOPIC, DEMONSTRATION_QOS)
        self.create_subscription(Scene, SCENE_TOPIC, self._on_scene, SCENE_QOS)
        joint_states = self.create_subscription(
            JointState, p['joint_states_topic'], self._on_joint_state, JOINT_STATE_QOS)
        self._max_demonstrations = int(p['max_demonstrations'])
        self._joint_states_topic = joint_states.topic_name
        self._bag = None
        self._typestore = None  # rosbags' decoder, for _cdr
        if p['bag_path']:
            # Opened last: a node that fails to start leaves no empty bag behind.
            from moirl_ros.bags import DemonstrationBag  # rosbags only when bags are wanted
            self._bag = DemonstrationBag(p['bag_path'], joint_states_topic=joint_states.topic_name,
                                         demonstration_topic=self._pub.topic_name,
                                         scene_topic=SCENE_TOPIC).open()
        self.create_service(Trigger, '~/start', self._on_start)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_timer(self._status_period, self._report_status)
        how = ('segmenting motions (speed > %g rad/s, still for %g s)'
               % (self._segmenter.velocity_threshold, self._segmenter.still_time)
               if self._mode == 'auto' else 'recording between ~/start and ~/stop')
        self.get_logger().info(
            f"{how} on {p['joint_states_topic']}; demonstrations at dt={self._dt} s on "
            f'{DEMONSTRATION_TOPIC}; waiting for a scene on {SCENE_TOPIC}')

    @staticmethod
    def _check_parameters(p: dict) -> None:
        check_parameter('mode', p['mode'], p['mode'] in MODES, f'one of {MODES}')
        check_parameter('effort_source', p['effort_source'],
                        p['effort_source'] in recording.EFFORT_SOURCES,
                        f'one of {recording.EFFORT_SOURCES}')
        check_parameter('estimator', p['estimator'], p['estimator'] in recording.ESTIMATORS,
                        f'one of {recording.ESTIMATORS}')
        for name in ('dt', 'velocity_threshold', 'still_time', 'max_gap', 'max_duration',
                     'speed_window', 'status_period'):
            check_positive(name, p[name])
        check_parameter('reorder_window', p['reorder_window'], p['reorder_window'] >= 0,
                        '>= 0')
        check_timer_period('status_period', p['status_period'], p['status_period'])
        check_parameter('max_gap', p['max_gap'], p['max_gap'] >= p['dt'] / 100.0,
                        f"at least dt / 100 ({p['dt'] / 100.0:g} s)")
        check_parameter('min_samples', p['min_samples'],
                        p['min_samples'] >= recording.MIN_SAMPLES, f'>= {recording.MIN_SAMPLES}')
        check_parameter('max_demonstrations', p['max_demonstrations'],
                        p['max_demonstrations'] >= 0, '>= 0 (0 = no limit)')
        check_topic_parameter('joint_states_topic', p['joint_states_topic'])
        check_parameter('id_prefix', p['id_prefix'],
                        re.fullmatch(r'[A-Za-z0-9_.-]*', p['id_prefix']) is not None,
                        "letters, digits, '_', '.' and '-' only")

    # ------------------------------------------------------------------ scene
    def _on_scene(self, msg: Scene) -> None:
        # The takes carry their scene, robot named: the learner reads the robot from it.
        msg.robot_name = name = msg.robot_name or self._default_robot
        try:
            # Checked here as the learner checks it (start, goal, boxes, robot, joints in the
            # robot's order), not only there: a take in a scene it refuses would be recorded
            # and then thrown away.
            robot = conversions.task_from_scene_msg(msg).robot
        except MoirlError as exc:
            self.get_logger().error(f'Scene {msg.name!r} ignored: {exc}')
            return
        names = tuple(robot.joint_names)
        if names != self._joint_names:
            if self._segmenter.recording or self._recording:
                self.get_logger().warning(
                    f'Scene {msg.name!r} changes the robot to {name!r}: the recording in '
                    'progress is discarded')
            self._segmenter.abort()
            self._buffer.clear()
            self._order.clear()
            self._recording = False
        self._robot, self._joint_names, self._scene = robot, names, msg
        self.get_logger().info(f'scene {msg.name!r} (robot {name!r}) received')
        pending, self._pending = self._pending, []
        for names_then, samples, how in pending:
            if names_then != names:
                self.get_logger().error(
                    f'demonstration rejected ({how}): recorded for joints {list(names_then)}, '
                    f"but the scene's robot has {list(names)}")
                continue
            self._finish(samples, how)

    # ------------------------------------------------------------------ samples
    def _on_joint_state(self, msg: JointState) -> None:
        if self._take_complete:
            return  # later motion (e.g. the learner's) is not recorded
        if self._use_receive_time:
            stamp = self.get_clock().now().nanoseconds * 1e-9
        else:
            stamp = conversions.time_to_seconds(msg.header.stamp)
        try:
            q, v, tau = conversions.joint_state_sample(msg, joint_names=self._joint_names,
                                                       stamp=stamp)
            # Only a bag needs the raw messages (with their arrival time), so only keep them
            # then.
            payload = ((self.get_clock().now().nanoseconds, msg) if self._bag is not None
                       else None)
            # None: a republished sample (e.g. the sim's start state before the first
            # command, sent again with its stamp): nothing new, and nothing wrong either.
            released = self._order.push(stamp, (q, v, tau, payload), content=q.tobytes())
        except InvalidJointStateError as exc:
            if 'back in time' in str(exc):
                self._backwards += 1
            self._rejections.reject(str(exc))
            if self._backwards >= CLOCK_RESTART_SAMPLES:
                self.get_logger().warning(
                    f"{self._backwards} samples in a row went back in time: the source's "
                    'clock restarted; discarding any recording in progress')
                self._backwards = 0
                self._order.clear()
                self._segmenter.abort()
                self._buffer.clear()
            return
        self._backwards = 0
        self._samples_seen += 1
        for stamp, sample in released or ():
            self._take(stamp, *sample)

    def _take(self, stamp: float, q, v, tau, payload) -> None:
        """One sample in stamp order: to the segmenter or the service mode's buffer."""
        if self._mode == 'auto':
            was = self._segmenter.state
            try:
                samples = self._segmenter.update(stamp, q, v, tau, payload)
            except RecordingInterruptedError as exc:
                # E.g. the simulation restarted while the teacher moved the arm.
                self.get_logger().error(f'motion not recorded: {exc}')
                return
            if was == recording.MotionSegmenter.SETTLING != self._segmenter.state:
                # The teacher's cue (and the teaching demo's): a motion from now on is taken.
                self.get_logger().info(
                    f'{READY}: the arm has been still for {self._segmenter.still_time:g} s; '
                    'the next motion is recorded')
            if self._segmenter.duration > self._max_duration:
                self.get_logger().error(
                    f'recording discarded: the arm has moved for more than max_duration '
                    f'({self._max_duration} s) without coming to rest'
                    + self._speed_text(self._segmenter.status()))
                self._segmenter.abort()
            if samples is not None:
                self._finish(samples, 'motion')
        elif self._recording:
            self._buffer.append(stamp, q, v, tau, payload)
            if self._buffer.duration > self._max_duration:
                self.get_logger().error(
                    f'recording discarded: longer than max_duration ({self._max_duration} s) '
                    'without ~/stop')
                self._recording = False
                self._buffer.clear()

    @staticmethod
    def _speed_text(status: recording.SegmenterStatus) -> str:
        speed = 'unknown' if status.speed is None else f'{status.speed:.3f} rad/s'
        return (f' (speed {speed}, threshold {status.threshold:.3f} rad/s; position noise '
                f'{status.position_noise:.1e} rad, which alone makes {status.noise_floor:.4f} '
                'rad/s)')

    def _report_status(self) -> None:
        """Say why no motion is cut: the arm never rests, or never stops."""
        if self._mode != 'auto' or self._take_complete:
            return
        status = self._segmenter.status()
        if self._samples_seen == 0:
            self.get_logger().info(f'no JointState on {self._joint_states_topic} yet',
                                   throttle_duration_sec=60.0)
            return
        if status.waited < self._status_period:
            return
        if status.state == recording.MotionSegmenter.SETTLING:
            self.get_logger().warning(
                f'no motion segmented: for {status.waited:.1f} s the arm has not been still '
                f'for still_time ({self._segmenter.still_time:g} s), which a motion must '
                'start from' + self._speed_text(status))
        elif status.state == recording.MotionSegmenter.MOVING:
            self.get_logger().warning(
                f'motion in progress for {status.waited:.1f} s: it has not come to rest (below '
                f'the threshold for {self._segmenter.still_time:g} s); discarded after '
                f'max_duration ({self._max_duration:g} s)' + self._speed_text(status))

    # ------------------------------------------------------------------ services
    def _on_start(self, request, response):
        if self._mode != 'service':
            response.success = False
            response.message = "mode is 'auto': motions are recorded when the arm moves"
        elif self._recording:
            response.success = False
            # The samples held for reordering are the recording's too.
            response.message = (f'already recording ({len(self._buffer) + len(self._order)} '
                                'samples)')
        elif self._take_complete:
            response.success = False
            response.message = (f'the take is complete: {self._n_published} demonstration(s) '
                                'published (parameter max_demonstrations)')
        else:
            self._buffer.clear()
            self._recording = True
            response.success = True
            response.message = 'recording'
            self.get_logger().info('recording started (~/start)')
        return response

    def _on_stop(self, request, response):
        if self._mode != 'service' or not self._recording:
            response.success = False
            response.message = ('not recording: call ~/start first' if self._mode == 'service'
                                else "mode is 'auto': there is nothing to stop")
            return response
        for stamp, sample in self._order.flush():    # the held newest samples are the take's
            self._take(stamp, *sample)
        self._recording = False
        samples = self._buffer.samples()
        self._buffer.clear()
        response.success, response.message = self._finish(samples, '~/stop')
        return response

    # ------------------------------------------------------------------ demonstrations
    def _finish(self, samples: recording.Samples, how: str) -> tuple[bool, str]:
        """Validate, resample and publish one recording; returns (published, message)."""
        what = f'{len(samples)} samples over {samples.duration:.3f} s ({how})'
        try:
            # What needs no robot model first: a bad recording is rejected even without a scene.
            smoothing = self._estimator == 'smoothing'
            times = recording.validate_samples(
                samples.times, samples.q, samples.v, samples.tau, min_samples=self._min_samples,
                max_gap=self._max_gap, sort=smoothing)[0]
            recording.knot_times(times[0], times[-1], self._dt)
            if self._scene is None:
                self._pending.append((self._joint_names, samples, how))
                text = (f'recording of {what} held: no scene on {SCENE_TOPIC} yet; it is '
                        'published when one arrives')
                self.get_logger().warning(text)
                return True, text
            # A segmented motion is cut where the smoothed speed crosses the threshold; a
            # take between ~/start and ~/stop loses the rest before and after its motion.
            cut = smoothing and (samples.span is not None or self._trim_rest)
            estimate = recording.estimate_trajectory(
                samples.times, samples.q, samples.v, samples.tau, dt=self._dt,
                model=self._robot.model, effort_source=self._effort_source,
                min_samples=self._min_samples, max_gap=self._max_gap,
                estimator=self._estimator, span=samples.span,
                motion_threshold=self._segmenter.velocity_threshold if cut else None,
                open_ends=samples.span is None)
            traj = estimate.trajectory
        except (InvalidDemonstrationError, InvalidOptionsError) as exc:
            text = f'demonstration rejected, {what}: {exc}'
            self.get_logger().error(text)
            return False, text
        self._n_published += 1
        demo_id = f'{self._id_prefix}-{self._n_published:04d}'
        msg = conversions.demonstration_to_msg(
            traj, scene_msg=self._scene, joint_names=self._joint_names, demo_id=demo_id,
            stamp=self.get_clock().now().to_msg(), start=estimate.start)
        # Bag first: once a subscriber has the demonstration, it is also durable in the bag.
        self._record_to_bag(samples, msg)
        self._pub.publish(msg)
        efforts = ('measured' if samples.tau is not None and self._effort_source != 'rnea'
                   else 'RNEA')
        if estimate.fit is not None:
            how_q = (f'positions smoothed (residual up to {estimate.fit.residual.max():.1e} '
                     'rad), velocities their derivative')
        else:
            how_q = ('positions interpolated, velocities '
                     + ('measured' if samples.v is not None else 'differentiated'))
        text = (f'published {demo_id}: {traj.horizon + 1} knots at dt={self._dt} s '
                f'({traj.horizon * self._dt:.2f} s from {estimate.start:.3f} s) from {what}; '
                f'{how_q}, efforts {efforts}')
        self.get_logger().info(text)
        problem = demonstration_limit_problem(self._robot, traj)
        if problem:
            # Published all the same (and bagged): the take is what the arm did. The learner
            # refuses it, so say so where the teacher is watching.
            self.get_logger().warning(f'{demo_id}: {problem}; irl_node rejects it')
        if self._take_complete:
            self.get_logger().info(f'take complete: {self._n_published} demonstration(s) '
                                   'published (parameter max_demonstrations); no more are '
                                   'recorded')
        return True, text

    @property
    def _take_complete(self) -> bool:
        return 0 < self._max_demonstrations <= self._n_published

    def _record_to_bag(self, samples: recording.Samples, msg: Demonstration) -> None:
        """Append the raw JointState stream, the Scene and the Demonstration to the bag."""
        if self._bag is None:
            return
        try:
            self._bag.append([(ns, self._cdr(js)) for ns, js in samples.payloads],
                             self._cdr(msg), self._cdr(msg.scene))
        except Exception as exc:  # noqa: BLE001 -- a failing bag must not cost the demonstration
            self.get_logger().error(f'could not write {msg.id} to {self._bag.path} (it is '
                                    f'published all the same): {type(exc).__name__}: {exc}')
            return
        self.get_logger().info(f'{msg.id} written to {self._bag.path} '
                               f'({self._bag.count} demonstration(s) there)')

    def _cdr(self, message) -> bytes:
        """CDR bytes of a message, cut to their true length.

        rclpy's serialize_message (rmw_fastrtps, Jazzy) returns a buffer of the *estimated*
        size: up to tens of bytes of uninitialised memory follow the message. rclpy reads such
        bytes back, rosbags (the bag reader) rejects them ("CDR message size mismatch"); so
        decode with rosbags once to find where the message really ends.
        """
        raw = bytes(serialize_message(message))
        if self._typestore is None:
            from moirl_ros.bags import make_typestore
            self._typestore = make_typestore()
        module = type(message).__module__.split('.')[0]
        msgdef = self._typestore.get_msgdef(f'{module}/msg/{type(message).__name__}')
        decode = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
        _, end = decode(raw[4:], 0, msgdef.cls, self._typestore)
        return raw[:4 + end]

    def destroy_node(self) -> None:
        if self._segmenter.recording or self._recording:
            # Ctrl-C mid-motion: an unfinished take is no demonstration; say it is gone.
            seconds = (self._segmenter.duration if self._mode == 'auto'
                       else self._buffer.duration)
            self.get_logger().warning(f'stopping: the recording in progress ({seconds:.2f} s) '
                                      'is discarded, unfinished')
        if self._bag is not None:
            try:
                self._bag.close()
            except (MoirlError, OSError) as exc:
                self.get_logger().error(f'could not close the bag: {exc}')
            self._bag = None
        super().destroy_node()


def _parser() -> argparse.ArgumentParser:
    lines = [f'  {name} (default {default!r}): {text}'
             for name, (default, text) in PARAMETERS.items()]
    return argparse.ArgumentParser(
        prog=NODE_NAME, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Record demonstrations from sensor_msgs/JointState and publish them as '
        f'moirl_msgs/Demonstration on {DEMONSTRATION_TOPIC} with the scene from {SCENE_TOPIC}.',
        epilog='ROS parameters (--ros-args -p NAME:=VALUE or --params-file FILE):\n'
        + '\n'.join(lines) + '\nServices: ~/start, ~/stop (std_srvs/Trigger, mode service).')


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; returns the exit status (2 for invalid parameters)."""
    return run_node(DemoRecorder, _parser(), argv)


if __name__ == '__main__':
    sys.exit(main())
