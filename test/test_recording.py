"""moirl_ros.core.recording: segmentation, resampling, velocities and RNEA torques (no ROS)."""

from moirl_ros.core import recording
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidJointStateError,
                                   InvalidOptionsError, RecordingInterruptedError)
from moirl_ros.core.recording import (CONTEXT_S, knot_times, motion_span, MotionSegmenter,
                                      position_noise, SampleBuffer, samples_to_trajectory,
                                      smooth_positions, SPEED_WINDOW_MIN_SAMPLES,
                                      SPEED_WINDOW_S, validate_samples, zoh_interval_means)
from moirl_ros.robots import load_robot
import numpy as np
import pinocchio as pin
import pytest

RATE_HZ = 250.0
N = 7


@pytest.fixture(scope='module')
def robot():
    return load_robot('iiwa14')


def min_jerk(t, t0, duration, q0, q1):
    """(K, n) positions and velocities of a minimum-jerk move q0 -> q1 over [t0, t0 + T]."""
    s = np.clip((t - t0) / duration, 0.0, 1.0)[:, None]
    q = q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = (q1 - q0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    return q, v


def still_move_still(*, still=0.5, move=1.0, tail=0.6, t0=100.0, seed=0):
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-0.5, 0.5, N)
    q1 = q0 + rng.uniform(-0.8, 0.8, N)
    t = t0 + np.arange(int(round((still + move + tail) * RATE_HZ))) / RATE_HZ
    q, v = min_jerk(t, t0 + still, move, q0, q1)
    return t, q, v


def run_segmenter(seg, t, q, v=None):
    found = []
    for k in range(len(t)):
        out = seg.update(t[k], q[k], None if v is None else v[k], payload=k)
        if out is not None:
            found.append(out)
    return found


@pytest.mark.parametrize('with_velocity', [True, False])
def test_segmenter_cuts_a_still_move_still_signal_with_its_rest_around_it(with_velocity):
    t, q, v = still_move_still()
    thr, still_time = 0.05, 0.25
    seg = MotionSegmenter(velocity_threshold=thr, still_time=still_time)
    found = run_segmenter(seg, t, q, v if with_velocity else None)
    assert len(found) == 1
    motion = found[0]
    # The true motion: the first and last samples whose speed exceeds the threshold.
    moving = np.flatnonzero(np.abs(v).max(axis=1) > thr)
    t_on, t_off = t[moving[0]], t[moving[-1]]
    # Handed over with the CONTEXT_S before the fit saw it move (the fit lags by less than
    # its window) and its still tail after it, contiguous.
    assert motion.times[0] <= t_on - (CONTEXT_S - SPEED_WINDOW_S)
    assert motion.times[-1] >= t_off + still_time
    assert list(motion.payloads) == list(range(motion.payloads[0], motion.payloads[-1] + 1))
    np.testing.assert_array_equal(motion.q, q[motion.payloads[0]:motion.payloads[-1] + 1])
    assert (motion.v is not None) == with_velocity and motion.tau is None
    # The span brackets the motion: from the speed fit's window that saw it move to the
    # first still sample (the fit lags by at most its window).
    start, stop = motion.span
    assert t_on - SPEED_WINDOW_S - 1.0 / RATE_HZ <= start <= t_on
    assert t_off <= stop <= t_off + SPEED_WINDOW_S + 1.0 / RATE_HZ
    # On the smoothed signal both ends are found within a sample of the true crossing.
    start, stop = motion_span(smooth_positions(motion.times, motion.q), thr)
    assert abs(start - t_on) < 1.5 / RATE_HZ and abs(stop - t_off) < 1.5 / RATE_HZ
    assert seg.state == MotionSegmenter.ARMED


def test_segmenter_waits_for_stillness_and_separates_two_motions():
    t, q, v = still_move_still()
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25)
    # Started mid-motion: that motion is not recorded (it would be half a demonstration).
    mid = int(0.9 * RATE_HZ)
    assert run_segmenter(seg, t[mid:], q[mid:], v[mid:]) == []
    assert seg.state == MotionSegmenter.ARMED
    # Two full motions back to back (the second starts from where the first ended).
    t2 = t + t[-1] - t[0] + 1 / RATE_HZ
    q2 = q - q[0] + q[-1]
    found = run_segmenter(seg, np.r_[t, t2], np.vstack([q, q2]), np.vstack([v, v]))
    assert len(found) == 2
    assert found[0].times[-1] < found[1].times[0]


def test_segmenter_pause_shorter_than_still_time_does_not_split():
    t = np.arange(int(2.4 * RATE_HZ)) / RATE_HZ
    q0, qm, q1 = np.zeros(N), np.full(N, 0.3), np.full(N, 0.6)
    qa, va = min_jerk(t, 0.5, 0.6, q0, qm)  # moves until 1.1 s ...
    qb, vb = min_jerk(t, 1.25, 0.6, np.zeros(N), q1 - qm)  # ... pauses 0.15 s, moves again
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.3)
    found = run_segmenter(seg, t, qa + qb, va + vb)
    assert len(found) == 1
    assert found[0].times[0] < 0.6 and found[0].times[-1] > 1.75


def test_segmenter_abort_and_bad_options():
    t, q, v = still_move_still()
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25)
    run_segmenter(seg, t[:int(1.0 * RATE_HZ)], q[:int(1.0 * RATE_HZ)], v[:int(1.0 * RATE_HZ)])
    assert seg.recording and seg.duration > 0.4
    seg.abort()
    assert seg.state == MotionSegmenter.SETTLING and seg.duration == 0.0
    for kwargs in ({'velocity_threshold': 0.0, 'still_time': 0.2},
                   {'velocity_threshold': 0.1, 'still_time': float('nan')}):
        with pytest.raises(InvalidOptionsError, match=next(iter(
                k for k, val in kwargs.items() if not val > 0))):
            MotionSegmenter(**kwargs)


def feed_until_interrupted(seg, t, q, v=None):
    """Feed samples; (motions found, index of the sample that raised or None, its text)."""
    found = []
    for k in range(len(t)):
        try:
            out = seg.update(t[k], q[k], None if v is None else v[k], payload=k)
        except RecordingInterruptedError as exc:
            assert 'more than max_gap 0.1 s' in str(exc)
            return found, k, str(exc)
        if out is not None:
            found.append(out)
    return found, None, None


@pytest.mark.parametrize('with_velocity', [True, False])
def test_segmenter_drops_a_motion_the_stream_breaks_and_records_the_next(with_velocity):
    t, q, v = still_move_still()
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25, max_gap=0.1)
    # The source stops 0.3 s mid-motion (samples 0.9-1.2 s lost): the motion is dropped.
    keep = (t < 100.9) | (t > 101.2)
    t, q, v = t[keep], q[keep], (v[keep] if with_velocity else None)
    found, k, text = feed_until_interrupted(seg, t, q, v)
    assert found == [] and k is not None and 'middle of a motion' in text
    assert seg.state == MotionSegmenter.SETTLING
    # What follows is the end of that motion, then rest: nothing, until a whole new motion.
    assert run_segmenter(seg, t[k + 1:], q[k + 1:], None if v is None else v[k + 1:]) == []
    t2, q2, v2 = still_move_still(t0=t[-1] + 1.0 / RATE_HZ)
    found = run_segmenter(seg, t2, q2 - q2[0] + q[-1], v2 if with_velocity else None)
    assert len(found) == 1 and found[0].times[0] > t2[0]


@pytest.mark.parametrize('with_velocity', [True, False])
def test_segmenter_after_a_restart_records_only_a_motion_it_saw_start(with_velocity):
    t, q, v = still_move_still()
    v = v if with_velocity else None
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25, max_gap=0.1)
    still = int(0.4 * RATE_HZ)
    assert run_segmenter(seg, t[:still], q[:still], None if v is None else v[:still]) == []
    assert seg.state == MotionSegmenter.ARMED
    # The source restarts 32 s later and its first sample is already moving (the recorder
    # saw it late): the motion's start is lost, so it is not recorded, not even partly.
    # The speed fit needs SPEED_WINDOW_MIN_SAMPLES samples after the gap to say so.
    later = t + 32.0
    start = int(0.7 * RATE_HZ)
    found, k, text = feed_until_interrupted(seg, later[start:], q[start:],
                                            None if v is None else v[start:])
    assert k == SPEED_WINDOW_MIN_SAMPLES - 1 and 'its start was not seen' in text
    assert text.startswith('no joint state for 32.')
    rest = start + k + 1
    assert run_segmenter(seg, later[rest:], q[rest:], None if v is None else v[rest:]) == []
    # The same restart with the arm still: the next motion is recorded from its new rest.
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25, max_gap=0.1)
    run_segmenter(seg, t[:still], q[:still], None if v is None else v[:still])
    found, k, _ = feed_until_interrupted(seg, later[still:], q[still:],
                                         None if v is None else v[still:])
    assert k is None and len(found) == 1
    assert found[0].times[0] >= later[still]            # no sample from before the gap
    assert np.diff(found[0].times).max() < 0.1


def test_segmenter_max_gap_must_be_positive():
    with pytest.raises(InvalidOptionsError, match='max_gap'):
        MotionSegmenter(velocity_threshold=0.05, still_time=0.25, max_gap=0.0)


def cubic(t, coeffs):
    """(K, n) values and derivatives of per-joint cubics sum_i c_i t^i."""
    powers = np.stack([t**i for i in range(4)], axis=1)
    dpowers = np.stack([i * t**max(i - 1, 0) for i in range(4)], axis=1)
    return powers @ coeffs, dpowers @ coeffs


@pytest.mark.parametrize('estimator, with_velocity, atol_q, atol_v', [
    ('interpolate', True, 1e-10, 1e-8), ('interpolate', False, 1e-10, 1e-8),
    # Smoothing: a noiseless cubic is fitted to within round-off of GCV's smallest lambda.
    ('smoothing', False, 1e-6, 1e-3)])
def test_resampling_reproduces_a_cubic(estimator, with_velocity, atol_q, atol_v, robot):
    rng = np.random.default_rng(1)
    coeffs = rng.normal(size=(4, N))
    # Jittered, non-uniform stamps starting at an odd time.
    t = 3.0007 + np.cumsum(rng.uniform(0.002, 0.006, 300))
    q, v = cubic(t - 3.0, coeffs)
    tau = np.zeros_like(q)
    traj = samples_to_trajectory(t, q, v if with_velocity else None, tau, dt=0.01,
                                 estimator=estimator)
    k = np.arange(traj.xs.shape[0])
    assert traj.xs.shape[0] == int(np.floor((t[-1] - t[0]) / 0.01 + 1e-9)) + 1
    q_true, v_true = cubic(t[0] + k * 0.01 - 3.0, coeffs)
    np.testing.assert_allclose(traj.xs[:, :N], q_true, rtol=0, atol=atol_q)
    np.testing.assert_allclose(traj.xs[:, N:], v_true, rtol=0, atol=atol_v)
    assert traj.dt == 0.01 and traj.us.shape == (traj.horizon, N)


def test_knot_grid():
    np.testing.assert_allclose(knot_times(2.0, 2.05, 0.01), 2.0 + 0.01 * np.arange(6))
    assert knot_times(0.0, 0.0299999999999, 0.01).size == 4  # round-off does not drop a knot
    with pytest.raises(InvalidDemonstrationError, match='2 knots'):
        knot_times(0.0, 0.015, 0.01)


def test_rnea_efforts_equal_pinocchio_rnea_on_the_samples(robot):
    t, q, v = still_move_still(still=0.1, tail=0.1)
    traj = samples_to_trajectory(t, q, v, dt=0.01, model=robot.model, estimator='interpolate')
    data = robot.model.createData()
    xs = traj.xs
    for k in range(traj.horizon):
        a = (xs[k + 1, N:] - xs[k, N:]) / traj.dt
        expected = pin.rnea(robot.model, data, xs[k, :N], xs[k, N:], a)
        np.testing.assert_allclose(traj.us[k], expected, rtol=0, atol=1e-9)
    # At rest the torque is gravity compensation, not zero.
    np.testing.assert_allclose(
        traj.us[0], pin.computeGeneralizedGravity(robot.model, data, xs[0, :N]), atol=1e-2)
    # Measured efforts win in 'auto', unless RNEA is asked for.
    tau = np.tile(np.arange(N, dtype=float), (len(t), 1))
    measured = samples_to_trajectory(t, q, v, tau, dt=0.01, model=robot.model)
    np.testing.assert_allclose(measured.us, np.tile(np.arange(N), (measured.horizon, 1)))
    forced = samples_to_trajectory(t, q, v, tau, dt=0.01, model=robot.model,
                                   effort_source='rnea', estimator='interpolate')
    np.testing.assert_allclose(forced.us, traj.us)


def test_measured_efforts_keep_each_intervals_impulse():
    t = np.array([0.0, 0.004, 0.008, 0.012, 0.016, 0.020, 0.024])
    tau = np.array([[1.0], [1.0], [3.0], [3.0], [3.0], [5.0], [5.0]])
    means = zoh_interval_means(t, tau, np.array([0.0, 0.01, 0.02]))
    # [0, 0.01): 1 for 8 ms, 3 for 2 ms; [0.01, 0.02): 3 for 10 ms.
    np.testing.assert_allclose(means, [[1.4], [3.0]])


def test_sample_buffer_keeps_velocities_only_when_every_sample_has_them():
    buf = SampleBuffer()
    for k in range(5):
        buf.append(0.01 * k, np.zeros(2), np.zeros(2) if k != 2 else None, np.ones(2), k)
    s = buf.samples()
    assert s.v is None and s.tau.shape == (5, 2) and s.payloads == (0, 1, 2, 3, 4)
    assert len(s) == 5 and s.duration == pytest.approx(0.04)
    assert len(buf.samples(stop=3)) == 3


def good_samples(k=50):
    t = 0.004 * np.arange(k)
    q = np.sin(np.outer(t, np.arange(1, N + 1)))
    return t, q


@pytest.mark.parametrize('case, match', [
    ('nan_position', 'positions hold NaN'),
    ('inf_velocity', 'velocities hold NaN or infinite'),
    ('nan_effort', 'efforts hold NaN'),
    ('backwards', 'not strictly increasing'),
    ('repeated_stamp', 'not strictly increasing'),
    ('nan_time', 'sample times hold NaN'),
    ('few_samples', 'has 3 samples; at least 10'),
    ('short', 'knots at dt'),
    ('gap', 'gap of 0.504 s between samples 24 and 25'),
    ('wrong_q_shape', r'positions must be \(50, n\)'),
    ('wrong_v_shape', r'velocities have shape \(50, 6\)'),
    ('rnea_without_model', 'no robot model'),
    ('wrong_model', 'nq=7'),
    ('effort_source', 'effort_source must be one of'),
    ('estimator', 'estimator must be one of'),
    ('rest_missing', 'moves at the first sample'),
    ('no_motion', 'smoothed speed stays below 0.05 rad/s'),
    ('measured_missing', "'measured' but the samples carry no efforts"),
])
def test_each_bad_recording_raises_naming_the_problem(case, match, robot):
    t, q = good_samples()
    v, tau, kwargs = None, np.zeros_like(q), {'dt': 0.01, 'min_samples': 10,
                                              'max_gap': 0.1, 'model': robot.model}
    if case == 'nan_position':
        q[7, 2] = np.nan
    elif case == 'inf_velocity':
        v = np.zeros_like(q)
        v[3, 0] = np.inf
    elif case == 'nan_effort':
        tau[1, 1] = np.nan
    elif case == 'backwards':
        t[20] = t[18]
        kwargs['estimator'] = 'interpolate'
    elif case == 'repeated_stamp':
        t[21] = t[20]
        kwargs['estimator'] = 'interpolate'
    elif case == 'nan_time':
        t[5] = np.nan
    elif case == 'few_samples':
        t, q, tau = t[:3], q[:3], tau[:3]
    elif case == 'short':
        kwargs['dt'] = 0.1
    elif case == 'gap':
        t[25:] += 0.5
    elif case == 'wrong_q_shape':
        q = q[:-1]
    elif case == 'wrong_v_shape':
        v = np.zeros((50, 6))
    elif case == 'rnea_without_model':
        tau, kwargs['model'] = None, None
    elif case == 'wrong_model':
        tau, q = None, q[:, :6]
    elif case == 'effort_source':
        kwargs['effort_source'] = 'guess'
    elif case == 'estimator':
        kwargs['estimator'] = 'guess'
    elif case == 'rest_missing':
        kwargs['motion_threshold'] = 0.05      # sin(t) moves from its first sample on
    elif case == 'no_motion':
        q, kwargs['motion_threshold'] = np.zeros_like(q) + 1e-4 * np.sin(t)[:, None], 0.05
    elif case == 'measured_missing':
        tau, kwargs['effort_source'] = None, 'measured'
    error = InvalidOptionsError if case in ('rnea_without_model', 'effort_source',
                                            'estimator') \
        else InvalidDemonstrationError
    with pytest.raises(error, match=match):
        samples_to_trajectory(t, q, v, tau, **kwargs)


def test_validate_samples_returns_float_arrays():
    t, q = good_samples()
    times, qq, v, tau = validate_samples(t.tolist(), q.tolist())
    assert times.dtype == float and qq.shape == (50, N) and v is None and tau is None
    traj = samples_to_trajectory(t, q, None, np.zeros_like(q), dt=0.01)
    assert isinstance(traj, Trajectory) and traj.nx == 2 * N and traj.nu == N


# ---------------------------------------------------------------------------------------------
# Streams as real drivers and people produce them (docs/recording.md)
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def kuka():
    from moirl_ros.core.tasks import get_task
    return get_task('kuka')


def segment(stamps, q, **options):
    """Motions a recorder cuts from samples in arrival order: time-ordered, repeats dropped."""
    order = np.argsort(stamps, kind='stable')
    seg = MotionSegmenter(velocity_threshold=0.05, still_time=0.25, max_gap=0.1, **options)
    found, last = [], None
    for k in order:
        if stamps[k] != last:
            out = seg.update(stamps[k], q[k])
            if out is not None:
                found.append(out)
        last = stamps[k]
    return found, seg


def feature_error(kuka, estimate, truth, t_start):
    """Return the largest feature error of an estimate (takes.feature_error)."""
    from moirl_ros.core import takes
    traj = estimate.trajectory
    true = takes.truth_trajectory(truth, kuka.model, t0=estimate.start - t_start, dt=traj.dt,
                                  horizon=traj.horizon)
    return takes.feature_error(kuka, traj, true).worst


@pytest.mark.parametrize('rate_hz, jitter_s, noise_rad', [
    (100.0, 2e-3, 2e-4), (250.0, 1e-3, 5e-5), (500.0, 2e-3, 2e-4), (1000.0, 2e-3, 2e-4)])
def test_a_jittered_noisy_positions_only_take_is_estimated_within_10_percent(
        kuka, rate_hz, jitter_s, noise_rad):
    from moirl_ros.core import takes
    rng = np.random.default_rng(7)
    truth = takes.expert_take(kuka, rng=rng)
    spec = takes.StreamSpec(rate_hz=rate_hz, jitter_s=jitter_s, noise_rad=noise_rad,
                            drop_fraction=0.05, duplicate_fraction=0.02)
    names = kuka.robot.joint_names
    stamps, q = takes.to_arrays(takes.sample_stream(truth, names, spec, rng, t_start=50.0),
                                names)
    if jitter_s and rate_hz >= 500:
        assert (np.diff(stamps) < 0).any()      # the stream does come out of order
    found, _ = segment(stamps, q)
    assert len(found) == 1
    motion = found[0]
    est = recording.estimate_trajectory(motion.times, motion.q, dt=0.01, model=kuka.model,
                                        span=motion.span, motion_threshold=0.05)
    assert feature_error(kuka, est, truth, 50.0) < 0.10


def test_position_noise_is_measured_on_a_moving_jittered_stream(kuka):
    from moirl_ros.core import takes
    rng = np.random.default_rng(3)
    truth = takes.expert_take(kuka, rng=rng)
    for noise in (5e-5, 2e-4):
        spec = takes.StreamSpec(rate_hz=250.0, jitter_s=2e-3, noise_rad=noise)
        _, q = takes.to_arrays(takes.sample_stream(truth, kuka.robot.joint_names, spec, rng,
                                                   t_start=0.0), kuka.robot.joint_names)
        np.testing.assert_allclose(position_noise(q), noise, rtol=0.2)
    assert position_noise(np.zeros((5, 7))).tolist() == [0.0] * 7


def test_the_segmenter_arms_on_noise_that_raw_differences_take_for_motion():
    rng = np.random.default_rng(0)
    t = 10.0 + np.arange(400) / 200.0
    q = 0.3 + 1e-4 * rng.standard_normal((t.size, N))
    # Sample-to-sample differences of this still arm exceed 0.05 rad/s so often that they
    # would never stay below it for still_time (50 samples).
    assert (np.abs(np.diff(q, axis=0)).max(axis=1) * 200.0 > 0.05).mean() > 0.3
    found, seg = segment(t, q)
    status = seg.status()
    assert found == [] and status.state == MotionSegmenter.ARMED
    assert status.threshold == 0.05 and 0.0 < status.noise_floor < 0.01
    assert status.position_noise == pytest.approx(1e-4, rel=0.3)
    # Noise far above the threshold's speed raises the threshold instead of faking motion.
    found, seg = segment(t, 0.3 + 3e-3 * rng.standard_normal((t.size, N)))
    assert found == [] and seg.state == MotionSegmenter.ARMED
    assert seg.status().threshold > 0.05


def test_a_stream_that_never_rests_reports_how_long_it_waited():
    t = np.arange(1000) / 250.0
    q = np.tile(np.sin(2.0 * t)[:, None], (1, N))
    found, seg = segment(t, q)
    status = seg.status()
    assert found == [] and status.state == MotionSegmenter.SETTLING
    assert status.waited == pytest.approx(t[-1] - t[0])
    assert status.speed > status.threshold


@pytest.mark.parametrize('rate_hz, jitter_s, steady', [
    (50.0, 2e-3, True), (100.0, 1e-3, True), (250.0, 0.0, True), (250.0, 1e-3, False)])
def test_jittered_stamps_of_a_steady_source_go_back_on_its_clock(
        kuka, rate_hz, jitter_s, steady):
    from moirl_ros.core import takes
    rng = np.random.default_rng(5)
    truth = takes.expert_take(kuka, rng=rng)
    spec = takes.StreamSpec(rate_hz=rate_hz, jitter_s=jitter_s, noise_rad=1e-4,
                            drop_fraction=0.05)
    samples = takes.sample_stream(truth, kuka.robot.joint_names, spec, rng, t_start=7.0)
    stamps, q = takes.to_arrays(samples, kuka.robot.joint_names)
    true = np.array([s.time for s in samples])
    clock = recording.steady_clock(np.sort(stamps))
    stats = recording.stream_statistics(stamps, q, velocity_threshold=0.05)
    if not steady:                   # a jitter of 1/4 period: not put back, drops unknown
        assert clock is None and stats.dropped is None
        return
    ticks, period = clock
    assert period == pytest.approx(1.0 / rate_hz, rel=1e-4)
    # Each stamp on its own tick: the ticks are the true times but for the fitted clock's
    # offset (the mean jitter, jitter / sqrt(K)) and a drift far below the jitter.
    offsets = ticks - np.sort(true)
    assert abs(offsets.mean()) < 4.0 * jitter_s / np.sqrt(true.size) + 1e-9
    assert np.ptp(offsets) < 0.2 * jitter_s + 1e-9
    expected_drops = int(round((true[-1] - true[0]) * rate_hz)) + 1 - true.size
    assert stats.rate_hz == pytest.approx(rate_hz, rel=1e-4)
    assert stats.dropped == expected_drops > 0


def test_stamp_order_restores_order_drops_repeats_and_rejects_late_or_clashing_samples():
    order = recording.StampOrder(0.01)
    released = []
    for stamp, content in ((1.000, b'a'), (1.004, b'b'), (1.002, b'c'), (1.004, b'b'),
                           (1.013, b'd'), (1.020, b'e')):
        out = order.push(stamp, content, content=content)
        released += [item for _, item in out or ()]
    assert released == [b'a', b'c', b'b']           # in stamp order; the repeat dropped
    assert len(order) == 2 and order.last_released == 1.004
    with pytest.raises(InvalidJointStateError, match='goes back in time'):
        order.push(1.001, b'x', content=b'x')
    with pytest.raises(InvalidJointStateError, match='with other positions'):
        order.push(1.013, b'y', content=b'y')      # held: another sample, same stamp
    with pytest.raises(InvalidJointStateError, match='with other positions'):
        order.push(1.004, b'z', content=b'z')      # released: likewise
    assert order.push(1.004, b'b', content=b'b') is None
    assert [item for _, item in order.flush()] == [b'd', b'e'] and len(order) == 0
    with pytest.raises(InvalidOptionsError, match='window'):
        recording.StampOrder(-1.0)
