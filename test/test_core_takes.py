"""Takes with exact ground truth: closed-form derivatives, rest, variants, streams."""

from moirl_ros.core import takes
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.recording import rnea_efforts
from moirl_ros.core.tasks import get_task
import numpy as np
import pinocchio as pin
import pytest

GRIPPER = 'gripper_finger_joint'


@pytest.fixture(scope='module')
def task():
    return get_task('kuka')


@pytest.fixture(scope='module')
def truths(task):
    return {v: takes.expert_take(task, variant=v, rng=np.random.default_rng(3))
            for v in takes.VARIANTS}


def test_scaling_rests_at_both_ends_whatever_the_warp():
    for warp in (-0.6, 0.0, 0.6):
        s = takes.TimeScaling(2.0, 1.0, warp)
        values = s(np.array([-1.0, 0.0, 2.0, 3.0]))
        assert np.allclose(values[0], [0.0, 0.0, 1.0, 1.0])
        assert np.allclose(values[1], 0.0) and np.allclose(values[2], 0.0)
        _, ds, _ = s(np.linspace(0.0, 2.0, 201))
        assert (ds >= 0).all()
    with pytest.raises(InvalidOptionsError, match='warp'):
        takes.TimeScaling(1.0, 1.0, 1.0)


@pytest.mark.parametrize('variant', takes.VARIANTS)
def test_velocity_and_acceleration_are_the_derivatives(truths, variant):
    truth = truths[variant]
    h = 1e-5
    # Junctions included: C2 there means the one-sided limits agree with the closed form.
    t = np.concatenate([np.linspace(-0.2, truth.duration + 0.2, 97), [0.0, truth.duration]])
    fd_v = (truth.q(t + h) - truth.q(t - h)) / (2 * h)
    fd_a = (truth.v(t + h) - truth.v(t - h)) / (2 * h)
    fd_a2 = (truth.q(t + h) - 2 * truth.q(t) + truth.q(t - h)) / h ** 2
    v_scale, a_scale = np.abs(truth.v(t)).max(), np.abs(truth.a(t)).max()
    assert np.abs(fd_v - truth.v(t)).max() < 1e-6 * v_scale
    assert np.abs(fd_a - truth.a(t)).max() < 1e-5 * a_scale
    assert np.abs(fd_a2 - truth.a(t)).max() < 1e-3 * a_scale
    q, v, a = truth.states(t)
    assert np.array_equal(q, truth.q(t)) and np.array_equal(v, truth.v(t))
    assert np.array_equal(a, truth.a(t))


@pytest.mark.parametrize('variant', takes.VARIANTS)
def test_at_rest_before_and_after(task, truths, variant):
    truth = truths[variant]
    before = np.array([-1.0, -0.1, 0.0])
    after = truth.duration + np.array([0.0, 0.1, 1.0])
    for t in (before, after):
        q, v, a = truth.states(t)
        assert np.allclose(q, q[0], atol=1e-12)
        assert np.abs(v).max() < 1e-12 and np.abs(a).max() < 1e-12
    demo = task.demonstration()
    n = truth.n
    assert np.allclose(truth.q([0.0])[0], demo.xs[0, :n], atol=1e-9)
    assert np.allclose(truth.q([truth.duration])[0], demo.xs[-1, :n], atol=1e-9)
    assert truth.duration >= task.duration_s


@pytest.mark.parametrize('variant', takes.VARIANTS)
def test_variants_collision_free_within_the_limits(task, truths, variant):
    truth = truths[variant]
    assert truth.variant == variant
    t = np.arange(0.0, truth.duration + 0.001, 0.002)
    q, v, _ = truth.states(t)
    traj = Trajectory(xs=np.hstack([q, v]), us=np.zeros((len(t) - 1, truth.n)), dt=0.002)
    assert task.collisions(traj) == 0
    assert task.limit_violation(traj) == 0.0
    assert (np.abs(v) <= task.model.velocityLimit).all()
    assert takes.check_take(task, truth) is None


def test_variants_differ_from_the_optimal_take(truths):
    base = truths['optimal']
    t = np.linspace(0.0, 1.0, 51)
    assert truths['time_warped'].duration > base.duration
    for variant, least in (('time_warped', 1e-2), ('smoothed', 3e-3), ('detoured', 1e-2)):
        other = truths[variant]
        q = other.q(t * other.duration)
        assert np.abs(q - base.q(t * base.duration)).max() > least, variant
    assert abs(truths['time_warped'].scaling.warp) >= 0.3
    assert np.linalg.norm(truths['detoured'].path.bump) >= 0.05


def test_takes_are_seeded(task):
    a = takes.expert_take(task, variant='detoured', rng=np.random.default_rng(5))
    b = takes.expert_take(task, variant='detoured', rng=np.random.default_rng(5))
    t = np.linspace(0.0, a.duration, 11)
    assert np.array_equal(a.q(t), b.q(t))


def test_duration_and_variant_checked(task):
    with pytest.raises(InvalidOptionsError, match='too short'):
        takes.expert_take(task, duration_s=0.5)
    with pytest.raises(InvalidOptionsError, match='unknown take variant'):
        takes.expert_take(task, variant='fast')
    slow = takes.expert_take(task, duration_s=3.0)
    assert slow.duration == 3.0


def test_truth_trajectory_uses_the_recorders_torques(task, truths):
    truth = truths['optimal']
    traj = takes.truth_trajectory(truth, task.model, t0=-0.02, dt=0.01, horizon=150)
    assert traj.xs.shape == (151, 14) and traj.us.shape == (150, 7)
    t = -0.02 + 0.01 * np.arange(151)
    assert np.array_equal(traj.xs[:, :7], truth.q(t))
    q, v = traj.xs[:, :7], traj.xs[:, 7:]
    assert np.array_equal(traj.us, rnea_efforts(task.model, q, v, 0.01))
    phi = task.make_ocp(horizon=150).features(traj)
    assert phi.shape == (len(task.feature_names),) and np.isfinite(phi).all()


def test_stream_rate_drops_and_shuffled_names(task, truths):
    truth = truths['optimal']
    names = task.robot.joint_names
    spec = takes.StreamSpec(rate_hz=250.0, drop_fraction=0.05, extra_joints=(GRIPPER,),
                            shuffle_names=True, rest_before_s=0.4, rest_after_s=0.3)
    samples = takes.sample_stream(truth, names, spec, np.random.default_rng(0),
                                  t_start=1000.0)
    full = takes.sample_times(truth, spec)
    assert np.allclose(np.diff(full), 1 / 250.0)
    assert full[0] == -0.4 and full[-1] <= truth.duration + 0.3 + 1e-9
    assert len(samples) == len(full) - round(0.05 * len(full))
    true = np.array([s.time for s in samples])
    steps = np.round(np.diff(true) * 250.0).astype(int)
    assert steps.min() == 1
    assert np.abs((true - 1000.0 + 0.4) * 250.0 - np.round((true - 1000.0 + 0.4) * 250.0)
                  ).max() < 1e-6                                  # on the regular grid
    assert np.array_equal([s.stamp for s in samples], true)       # no jitter
    orders = {s.names for s in samples}
    assert len(orders) > 1
    for s in samples:
        assert sorted(s.names) == sorted((*names, GRIPPER))
        assert s.velocity.size == 0 and s.effort.size == 0
        assert s.position[s.names.index(GRIPPER)] == takes.EXTRA_JOINT_POSITION
    stamps, q = takes.to_arrays(samples, names)
    assert np.allclose(q, truth.q(stamps - 1000.0), atol=1e-12)


def test_stream_jitter_noise_and_duplicates(task, truths):
    truth = truths['optimal']
    names = task.robot.joint_names
    spec = takes.StreamSpec(rate_hz=500.0, jitter_s=0.002, noise_rad=2e-4, drop_fraction=0.0,
                            duplicate_fraction=0.1)
    samples = takes.sample_stream(truth, names, spec, np.random.default_rng(1), t_start=5.0)
    n_true = len(takes.sample_times(truth, spec))
    assert len(samples) == n_true + round(0.1 * n_true)
    stamps = np.array([s.stamp for s in samples])
    true = np.array([s.time for s in samples])
    assert 0.0015 < np.std(stamps - true) < 0.0025
    assert (np.diff(stamps) < 0).any()          # out of order at 2 ms jitter and 500 Hz
    repeats = [i for i in range(1, len(samples)) if samples[i].time == samples[i - 1].time]
    assert len(repeats) == round(0.1 * n_true)
    assert all(samples[i].stamp == samples[i - 1].stamp for i in repeats)
    _, q = takes.to_arrays(samples, names)
    noise = q - truth.q(true - 5.0)
    assert 1.5e-4 < noise.std() < 2.5e-4


def test_stream_velocities_and_efforts(task, truths):
    truth = truths['smoothed']
    names = task.robot.joint_names
    rng = np.random.default_rng(2)
    exact = takes.StreamSpec(velocity='exact', effort='exact', extra_joints=(GRIPPER,),
                             shuffle_names=True)
    samples = takes.sample_stream(truth, names, exact, rng, t_start=10.0, model=task.model)
    data = task.model.createData()
    for s in samples[::25]:
        t = np.array([s.time - 10.0])
        idx = [s.names.index(j) for j in names]
        assert np.allclose(s.velocity[idx], truth.v(t)[0])
        tau = pin.rnea(task.model, data, truth.q(t)[0], truth.v(t)[0], truth.a(t)[0])
        assert np.allclose(s.effort[idx], tau)
    partial = takes.StreamSpec(velocity='partial', effort='partial')
    samples = takes.sample_stream(truth, names, partial, rng, t_start=10.0, model=task.model)
    with_v = np.mean([s.velocity.size > 0 for s in samples])
    with_tau = np.mean([s.effort.size > 0 for s in samples])
    assert 0.3 < with_v < 0.7 and 0.3 < with_tau < 0.7
    noisy = takes.StreamSpec(velocity='noisy', velocity_noise=0.05)
    samples = takes.sample_stream(truth, names, noisy, rng, t_start=10.0)
    err = np.array([s.velocity - truth.v([s.time - 10.0])[0] for s in samples])
    assert 0.04 < err.std() < 0.06
    with pytest.raises(InvalidOptionsError, match='model'):
        takes.sample_stream(truth, names, exact, rng, t_start=0.0)
    with pytest.raises(InvalidOptionsError, match='velocity'):
        takes.StreamSpec(velocity='measured')
