"""Demonstrations: the Trajectory type, its validation, resampling and velocities."""

from moirl_ros.core.demo import resample, Trajectory, validate_trajectory, velocity_from_positions
from moirl_ros.core.errors import InvalidDemonstrationError, MoirlError
import numpy as np
import pytest


def make(T=10, nx=4, nu=2, dt=0.05):
    rng = np.random.default_rng(0)
    return Trajectory(xs=rng.normal(size=(T + 1, nx)), us=rng.normal(size=(T, nu)), dt=dt)


def test_trajectory_owns_a_read_only_copy():
    xs = np.zeros((4, 2))
    traj = Trajectory(xs=xs, us=np.zeros((3, 1)), dt=0.1)
    xs[0, 0] = 7.0
    assert traj.xs[0, 0] == 0.0
    with pytest.raises(ValueError):
        traj.xs[0, 0] = 1.0
    assert (traj.horizon, traj.nx, traj.nu) == (3, 2, 1)
    np.testing.assert_allclose(traj.times, [0, 0.1, 0.2, 0.3])


def test_valid_trajectory_passes():
    traj = make()
    assert validate_trajectory(traj, nx=4, nu=2, dt=0.05, horizon=10) is traj


@pytest.mark.parametrize('mutate, kwargs, words', [
    (lambda xs, us: xs.__setitem__((3, 1), np.nan), {}, 'NaN or infinite'),
    (lambda xs, us: us.__setitem__((2, 0), np.inf), {}, 'us holds'),
    (None, {'nx': 6}, 'state dimension is 4'),
    (None, {'nu': 3}, 'control dimension is 2'),
    (None, {'dt': 0.01}, 'dt is 0.05'),
    (None, {'horizon': 20}, 'T=10'),
])
def test_bad_demonstrations_raise_naming_the_problem(mutate, kwargs, words):
    traj = make()
    if mutate is not None:
        xs, us = np.array(traj.xs), np.array(traj.us)
        mutate(xs, us)
        traj = Trajectory(xs=xs, us=us, dt=traj.dt)
    with pytest.raises(InvalidDemonstrationError, match=words) as info:
        validate_trajectory(traj, **kwargs)
    assert isinstance(info.value, MoirlError)


def test_too_few_knots_and_inconsistent_lengths_raise():
    with pytest.raises(InvalidDemonstrationError, match='knots'):
        validate_trajectory(Trajectory(xs=np.zeros((2, 4)), us=np.zeros((1, 2)), dt=0.05))
    with pytest.raises(InvalidDemonstrationError, match='rows'):
        validate_trajectory(Trajectory(xs=np.zeros((5, 4)), us=np.zeros((5, 2)), dt=0.05))
    with pytest.raises(InvalidDemonstrationError, match='dt'):
        validate_trajectory(Trajectory(xs=np.zeros((5, 4)), us=np.zeros((4, 2)), dt=-1.0))
    with pytest.raises(InvalidDemonstrationError, match='numeric'):
        Trajectory(xs=[['a']], us=np.zeros((1, 1)), dt=0.1)


def test_resample_keeps_linear_motion_exact():
    t = np.arange(21) * 0.01
    xs = np.column_stack([2.0 * t, 1.0 - t])
    src = Trajectory(xs=xs, us=np.ones((20, 1)), dt=0.01)
    out = resample(src, 0.05)
    assert out.dt == 0.05 and out.horizon == 4
    np.testing.assert_allclose(out.xs[:, 0], 2.0 * np.arange(5) * 0.05, atol=1e-12)
    np.testing.assert_allclose(out.us, 1.0)


def test_velocity_by_differences():
    q = np.column_stack([np.arange(6) * 0.1 * 3.0])
    np.testing.assert_allclose(velocity_from_positions(q, 0.1), 3.0)
    with pytest.raises(InvalidDemonstrationError):
        velocity_from_positions(np.array([[np.nan], [1.0]]), 0.1)
