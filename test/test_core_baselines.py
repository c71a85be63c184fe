"""PI2-IRL and IS-IRL on real Crocoddyl (PM1).

Result type, history, determinism, learning, and the dynamic consistency of the noisy initial
rollouts.
"""

from moirl_ros import api
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.irl import IrlResult, isirl, IsIrlOptions, pi2irl, Pi2IrlOptions
from moirl_ros.core.irl.metrics import cost_ratio
from moirl_ros.core.irl.sampling import (integrate_controls, noisy_rollouts, RolloutNoise,
                                         stomp_covariance)
from moirl_ros.core.tasks import get_task
import numpy as np
import pytest


@pytest.fixture(scope='module')
def pm1():
    task = get_task('pm1')
    return task, task.demonstration()


def _ratio(task, w, demo):
    ocp = task.make_ocp()
    traj = ocp.solve(w, x0=demo.xs[0], tol=1e-6 * float(np.max(w)), max_iter=300).trajectory
    return cost_ratio(ocp, task.expert_weights, traj, demo)


def test_noisy_rollouts_are_dynamically_consistent_and_local(pm1):
    task, demo = pm1
    ocp = task.make_ocp()
    rollouts = noisy_rollouts(ocp, demo, rng=np.random.default_rng(3))
    assert len(rollouts) == 20
    ocp.problem.x0 = demo.xs[0]
    for r in rollouts:
        np.testing.assert_array_equal(r.xs[0], demo.xs[0])
        # Crocoddyl's own integration of the same controls gives the same states.
        xs = np.array(ocp.problem.rollout(list(r.us)))
        np.testing.assert_allclose(xs, r.xs, atol=1e-12)
        assert 0 < np.abs(r.us - demo.us).max() < 0.5 * np.abs(demo.us).max()
    again = noisy_rollouts(ocp, demo, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(again[7].us, rollouts[7].us)
    # Local: no sample farther than 1.5 m from the demonstration at any knot (10 m task).
    assert max(np.abs(r.xs[:, :2] - demo.xs[:, :2]).max() for r in rollouts) < 1.5


def test_stomp_noise_is_smooth_and_pinned_at_the_ends():
    cov = stomp_covariance(30)
    assert cov.shape == (30, 30) and np.isclose(cov.diagonal().max(), 1.0)
    assert cov[0, 0] < 0.1 * cov[15, 15]
    np.testing.assert_allclose(cov, cov.T, atol=1e-12)


def test_integrate_controls_rejects_wrong_shapes(pm1):
    task, demo = pm1
    with pytest.raises(InvalidOptionsError):
        integrate_controls(task.make_ocp(), demo.xs[0], demo.us[:-1])


def test_pi2irl_result_history_and_improvement(pm1):
    task, demo = pm1
    res = pi2irl(demo, features=task.make_ocp(), rng=np.random.default_rng(0))
    assert isinstance(res, IrlResult)
    assert res.iterations == 1 and res.oc_solves == 1
    rec = res.history[0]
    assert rec.n_samples == 20 and rec.wall_time_s > 0
    assert np.isfinite(rec.m1) and np.isfinite(rec.m2)
    assert len(res.samples[0]) == 20
    w0 = np.full(len(res.weights), Pi2IrlOptions().w0)
    # The control cost stays at w0 (path-integral IRL takes it as known).
    assert res.weights_by_name()['running/ureg'] == pytest.approx(w0[0])
    assert _ratio(task, res.weights, demo) < 0.5 * _ratio(task, w0, demo)
    again = pi2irl(demo, features=task.make_ocp(), rng=np.random.default_rng(0))
    np.testing.assert_array_equal(again.weights, res.weights)


def test_isirl_result_history_determinism_and_improvement(pm1):
    task, demo = pm1
    opts = IsIrlOptions(max_iter=4)
    seen = []
    res = isirl(demo, features=task.make_ocp(), rng=np.random.default_rng(0), options=opts,
                callback=seen.append)
    assert isinstance(res, IrlResult)
    assert 1 <= res.iterations <= 4 and len(seen) == res.iterations
    assert [r.n_samples for r in res.history] == [21 + i for i in range(res.iterations)]
    assert [r.oc_solves for r in res.history] == list(range(1, res.iterations + 1))
    assert all(np.isfinite(r.m1) and np.isfinite(r.m2) for r in res.history)
    assert len(res.samples[0]) == 20 + res.iterations
    w0 = np.full(len(res.weights), opts.w0)
    assert _ratio(task, res.weights, demo) < 0.5 * _ratio(task, w0, demo)
    again = isirl(demo, features=task.make_ocp(), rng=np.random.default_rng(0), options=opts)
    np.testing.assert_array_equal(again.weights, res.weights)
    other = isirl(demo, features=task.make_ocp(), rng=np.random.default_rng(1), options=opts)
    assert not np.array_equal(other.weights, res.weights)


def test_baselines_are_registered_and_options_validated():
    assert {'mo', 'is', 'pi2'} <= set(api.ALGORITHMS)
    assert api.baseline_options('is', 'kuka').upper_bound == 1.0
    assert api.baseline_options('pi2', 'pm1').upper_bound is None
    # Under the Kuka's bound IS-IRL fixes no weight; unbounded, the control weight pins the
    # scale of w (api.baseline_options says why).
    assert api.baseline_options('is', 'kuka').fixed == ()
    assert api.baseline_options('is', 'pm1').fixed == ('running/ureg',)
    assert api.baseline_options('pi2', 'kuka').fixed == ('running/ureg',)
    with pytest.raises(InvalidOptionsError):
        IsIrlOptions(beta_max=0.5)
    with pytest.raises(InvalidOptionsError):
        Pi2IrlOptions(l1=-1.0)
    with pytest.raises(InvalidOptionsError):
        RolloutNoise(n=0)


def test_isirl_on_the_kuka_reaches_the_goal_only_outside_the_joint_limits():
    """IS-IRL on the Kuka reaches the goal only outside the joint limits.

    The paper's IS-IRL reaches the target on the Kuka (its Table III), in a problem without
    joint limits. Ours, with the defaults of api.baseline_options, does too there, by leaving
    a joint limit; with the limits in the problem it reaches the goal through a box, and
    MO-IRL's ratio is the better one.
    """
    free = api.learn('kuka', algorithm='is', n_rollouts=0, joint_limits=False).evaluation
    assert free.collisions == 0 and free.goal_distance < 0.02 and free.cost_ratio < 1.1
    assert free.limit_violation > 0.2
    limited = api.learn('kuka', algorithm='is', n_rollouts=0)
    ev = limited.evaluation
    assert ev.limit_violation == 0 and ev.goal_distance < limited.task.goal_tolerance
    assert ev.collisions > 0
    assert api.learn('kuka', n_rollouts=0).evaluation.cost_ratio < ev.cost_ratio
