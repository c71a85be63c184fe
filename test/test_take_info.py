"""moirl take-info on real bags: jittered noisy takes, a stream that never rests, bad input."""

from __future__ import annotations

import json
import math

from builtin_interfaces.msg import Time
from moirl_ros import bags, cli, conversions
from moirl_ros.core import takes
from moirl_ros.core.errors import BagMessageTypeError, BagTopicError, UnknownRobotError
from moirl_ros.core.tasks import get_task
from moirl_ros.take_info import take_info
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

T0 = 1000.0             # source-clock time (s) of the first take's start
RATE = 250.0
JITTER = 1e-3
NOISE = 1e-4
SPEC = takes.StreamSpec(rate_hz=RATE, jitter_s=JITTER, noise_rad=NOISE, rest_before_s=0.6,
                        rest_after_s=0.6, extra_joints=('gripper_finger_joint',),
                        shuffle_names=True)


def _stamp(t: float) -> Time:
    sec = int(math.floor(t))
    return Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _joint_state(stamp: float, names, position) -> JointState:
    msg = JointState(name=list(names), position=[float(p) for p in position])
    msg.header.stamp = _stamp(stamp)
    return msg


@pytest.fixture(scope='module')
def kuka():
    task = get_task('kuka')
    truth = takes.expert_take(task)
    # The way back: the same path reversed, from the goal to the start.
    demo = task.demonstration()
    back_path = takes.Path(demo.times, np.asarray(demo.xs[::-1, :task.nq]))
    back = takes.GroundTruth(back_path, takes.TimeScaling(truth.duration, back_path.span))
    return task, truth, back


@pytest.fixture(scope='module')
def stream(kuka):
    """Return the JointStates of two takes apart by rest, and four bad ones before them."""
    task, truth, back = kuka
    names = task.robot.joint_names
    rng = np.random.default_rng(19)
    first = takes.sample_stream(truth, names, SPEC, rng, t_start=T0)
    t_back = T0 + truth.duration + SPEC.rest_after_s + SPEC.rest_before_s + 1.0 / RATE
    second = takes.sample_stream(back, names, SPEC, rng, t_start=t_back)
    messages = [(s.time, _joint_state(s.stamp, s.names, s.position)) for s in first + second]
    q0 = first[0].position
    bad = [_joint_state(T0 - 0.5, first[0].names, [math.nan] * len(q0)),
           _joint_state(T0 - 0.45, first[0].names, [math.nan] * len(q0)),
           _joint_state(T0 - 0.4, *zip(*[(n, p) for n, p in zip(first[0].names, q0)
                                         if n != 'iiwa_joint_1'])),   # a joint missing
           _joint_state(0.0, first[0].names, q0)]                      # no stamp
    for k, msg in enumerate(bad):
        messages.append((T0 - 0.5 + 0.05 * k + 1e-4, msg))
    messages.sort(key=lambda m: m[0])
    return messages, (T0, t_back)


def _write(path, messages, *, scene=None, demonstrations=()):
    """Write a bag of (true time s, JointState), received 1 ms after it; a Scene first."""
    with bags.BagWriter(path) as bag:
        bag.add_topic('/joint_states', bags.JOINT_STATE_TYPE)
        first_ns = int((messages[0][0] + 1e-3) * 1e9)
        if scene is not None:
            bag.add_topic(bags.SCENE_TOPIC, bags.SCENE_TYPE)
            bag.write(bags.SCENE_TOPIC, serialize_message(scene), first_ns - 1, validate=True)
        for t, msg in messages:
            bag.write('/joint_states', serialize_message(msg), int((t + 1e-3) * 1e9),
                      validate=True)
        if demonstrations:
            bag.add_topic(bags.DEMONSTRATION_TOPIC, bags.DEMONSTRATION_TYPE)
            for msg in demonstrations:
                bag.write(bags.DEMONSTRATION_TOPIC, serialize_message(msg),
                          int((messages[-1][0] + 0.01) * 1e9), validate=True)
    return path


@pytest.fixture(scope='module')
def two_takes(tmp_path_factory, kuka, stream):
    task = kuka[0]
    path = _write(tmp_path_factory.mktemp('takes') / 'bag', stream[0],
                  scene=conversions.scene_to_msg(task.scene))
    return path, take_info(path)


def test_stream_statistics_near_the_spec(two_takes):
    info = two_takes[1]
    s = info.stream
    # A jitter of a quarter period hides which ticks are empty: the rate is the one received
    # (5 % dropped), the drops unknown.
    assert s.rate_hz == pytest.approx(RATE * (1.0 - SPEC.drop_fraction), rel=0.03)
    assert s.dropped is None and 'dropped         unknown' in info.format()
    assert s.jitter_s == pytest.approx(JITTER, rel=0.3)
    assert float(s.position_noise.max()) == pytest.approx(NOISE, rel=0.3)
    assert s.gaps == 0 and s.threshold >= 0.05 and 0 < s.noise_floor < 0.01
    # The gripper joint is ignored, names in any order are put in the robot's order.
    assert info.joint_names == tuple(f'iiwa_joint_{i}' for i in range(1, 8))
    # The bad messages, grouped by reason.
    counts = sorted(info.rejected.values())
    assert counts == [1, 1, 2] and sum(counts) == 4
    reasons = ' | '.join(info.rejected)
    assert 'NaN' in reasons and 'lacks joints' in reasons and 'stamp is zero' in reasons


def test_two_takes_cut_with_their_features(two_takes, kuka):
    path, info = two_takes
    task, truth, back = kuka
    assert len(info.takes) == 2, info.format()
    names = task.make_ocp().feature_names
    for take, t_start in zip(info.takes, (T0, T0 + truth.duration + 1.2 + 1 / RATE)):
        assert take.error is None and take.feature_error is None, take
        assert tuple(take.features) == names
        assert all(math.isfinite(v) for v in take.features.values())
        assert take.features['running/ureg'] > 0
        # Cut where the smoothed speed crosses velocity_threshold: inside the motion (whose
        # minimum-jerk ends are slow: 0.25 s of each end of this one are below 0.05 rad/s).
        assert t_start <= take.start < t_start + 0.4
        assert t_start + truth.duration - 0.4 < take.start + take.duration
        assert take.start + take.duration <= t_start + truth.duration + 0.02
        assert take.knots == round(take.duration / 0.01) + 1
        assert "scene 'kuka' from the bag" in take.scene
    assert info.nothing_cut_because is None
    text = info.format()
    assert 'Auto mode cuts 2 motion(s):' in text
    assert f'rate            {info.stream.rate_hz:.1f} Hz' in text
    data = json.loads(json.dumps(info.to_json()))
    assert [t['knots'] for t in data['takes']] == [t.knots for t in info.takes]
    assert data['stream']['rate_hz'] == pytest.approx(info.stream.rate_hz)
    assert set(data['takes'][0]['features']) == set(names)


def test_cli_prints_the_report_and_json(two_takes, capsys):
    path, info = two_takes
    assert cli.main(['take-info', str(path), '--params', 'config/demo_recorder.yaml',
                     '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data == json.loads(json.dumps(info.to_json()))      # the defaults are the file's


def test_demonstrations_in_the_bag_matched_to_takes(tmp_path, kuka, stream, two_takes):
    task = kuka[0]
    info = two_takes[1]
    scene = conversions.scene_to_msg(task.scene)
    traj = takes.truth_trajectory(kuka[1], task.model, t0=0.0, dt=0.01, horizon=20)
    demos = [conversions.demonstration_to_msg(
        traj, scene_msg=scene, joint_names=task.robot.joint_names, demo_id=demo_id,
        stamp=_stamp(T0 + 10.0), start=start)
        for demo_id, start in (('demo-0001', info.takes[1].start + 0.003),
                               ('demo-0002', info.takes[0].start + 0.5))]
    path = _write(tmp_path / 'bag', stream[0], scene=scene, demonstrations=demos)
    got = take_info(path)
    assert [(d.id, d.take) for d in got.demonstrations] == [('demo-0001', 2),
                                                            ('demo-0002', None)]
    assert got.takes[1].demonstrations == ('demo-0001',)
    assert 'demo-0002  (/moirl/demonstration) knot 0 at' in got.format()


def test_a_stream_that_never_rests_says_why_nothing_is_cut(tmp_path, kuka, capsys):
    task = kuka[0]
    rng = np.random.default_rng(3)
    names = task.robot.joint_names
    t = T0 + np.arange(0.0, 6.0, 1.0 / RATE)
    q0 = task.scene.start
    messages = []
    for ti in t:
        q = q0 + 0.3 * np.sin(2.0 * math.pi * 0.4 * (ti - T0)) + rng.normal(0, NOISE, q0.size)
        messages.append((ti, _joint_state(ti + rng.normal(0, JITTER), names, q)))
    path = _write(tmp_path / 'moving', messages)
    info = take_info(path)
    assert info.takes == () and info.status.state == 'settling'
    why = info.nothing_cut_because
    assert 'has not been still for still_time (0.25 s)' in why and 'threshold' in why
    assert info.status.waited > 5.0
    assert cli.main(['take-info', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'Auto mode cuts 0 motion(s):' in out and 'Nothing cut: for 6.0 s' in out


@pytest.mark.parametrize('args, error, words', [
    (['{missing}'], None, 'no such bag'),
    (['{bag}', '--topic', '/nope'], BagTopicError, 'no topic /nope in the bag'),
    (['{bag}', '--topic', '/moirl/scene'], BagMessageTypeError,
     'carries moirl_msgs/msg/Scene, not sensor_msgs/msg/JointState'),
    (['{bag}', '--robot', 'r2d2'], UnknownRobotError, "unknown robot 'r2d2'"),
    (['{bag}', '--max-gap', '1e-5'], None, '--max-gap must be at least dt / 100'),
    (['{bag}', '--params', '{params}'], None, 'parameter still_time must be a number'),
], ids=['no-bag', 'no-topic', 'not-joint-state', 'no-robot', 'bad-option', 'bad-params'])
def test_bad_input_is_one_clear_error(two_takes, tmp_path, capsys, args, error, words):
    params = tmp_path / 'params.yaml'
    params.write_text('/**:\n  ros__parameters:\n    still_time: soon\n')
    argv = [a.format(missing=tmp_path / 'nothing', bag=two_takes[0], params=params)
            for a in args]
    assert cli.main(['take-info', *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith('moirl take-info: error: ') and words in err
    assert len(err.strip().splitlines()) == 1
    if error is not None:
        options = dict(zip(argv[1::2], argv[2::2]))
        with pytest.raises(error, match=words.replace('(', r'\(').replace(')', r'\)')):
            take_info(argv[0], topic=options.get('--topic'), robot=options.get('--robot'))
