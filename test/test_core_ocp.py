"""FeatureOCP on real Crocoddyl (PM1): features, the cost invariant, weights in place."""

import crocoddyl
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidWeightsError,
                                   SolverDivergedError)
from moirl_ros.core.ocp import FeatureOCP, Penalty
from moirl_ros.core.tasks import get_task
import numpy as np
import pytest


@pytest.fixture(scope='module')
def task():
    return get_task('pm1')


@pytest.fixture()
def ocp(task):
    return task.make_ocp()


def test_feature_names_in_explicit_order(ocp):
    assert ocp.feature_names == (
        'running/goal', 'running/xreg', 'running/ureg', 'running/obstacle_0',
        'terminal/goal', 'terminal/xreg', 'terminal/obstacle_0')
    assert ocp.n_features == 7


def test_invariant_w_dot_phi_equals_problem_cost(task, ocp):
    rng = np.random.default_rng(1)
    traj = task.demonstration()
    for _ in range(5):
        w = rng.uniform(0, 2, ocp.n_features)
        phi = ocp.features(traj)
        assert w @ phi == pytest.approx(ocp.cost(traj, w), rel=1e-10, abs=1e-12)
    sol = ocp.solve(w)
    assert sol.cost == pytest.approx(w @ ocp.features(sol.trajectory), rel=1e-10)


def _with_speed_penalty(ocp, *, name='speed', scale=3.0, limit=0.1):
    """PM1's features plus a Penalty on each velocity beyond +-limit."""
    state = ocp.state
    big = 1e10
    act = crocoddyl.ActivationModelQuadraticBarrier(crocoddyl.ActivationBounds(
        np.array([-big, -big, -limit, -limit]), np.array([big, big, limit, limit])))
    cost = crocoddyl.CostModelResidual(
        state, act, crocoddyl.ResidualModelState(state, np.zeros(state.nx), ocp.nu))
    actuation = crocoddyl.ActuationModelFull(state)
    return FeatureOCP(
        state=state, nu=ocp.nu, x0=ocp.x0, horizon=ocp.horizon, dt=ocp.dt,
        running=ocp.running, terminal=ocp.terminal,
        make_differential=lambda costs: crocoddyl.DifferentialActionModelFreeFwdDynamics(
            state, actuation, costs),
        penalties=[Penalty(name, cost, scale)])


def test_penalty_adds_its_scaled_cost_and_no_feature(task, ocp):
    """A Penalty enters every knot with weight scale * max(w); the features stay.

    The cost grows by 3 max(w) (dt sum_t 0.5 |excess_t|^2 + 0.5 |excess_T|^2).
    """
    penalised = _with_speed_penalty(ocp)
    assert penalised.feature_names == ocp.feature_names
    traj = task.demonstration()
    np.testing.assert_array_equal(penalised.features(traj), ocp.features(traj))
    excess = np.maximum(np.abs(traj.xs[:, 2:]) - 0.1, 0.0)
    per_knot = 0.5 * np.sum(excess ** 2, axis=1)
    assert per_knot.max() > 0                                      # the penalty binds
    w = np.random.default_rng(3).uniform(0.1, 2.0, ocp.n_features)
    expect = w @ ocp.features(traj) + 3.0 * w.max() * (ocp.dt * per_knot[:-1].sum()
                                                       + per_knot[-1])
    assert penalised.cost(traj, w) == pytest.approx(expect, rel=1e-10)
    sol = penalised.solve(w)
    assert sol.cost == pytest.approx(penalised.cost(sol.trajectory, w), rel=1e-10)
    assert np.abs(sol.trajectory.xs[:, 2:]).max() < np.abs(ocp.solve(w).trajectory.xs[:, 2:]).max()


def test_bad_penalties_are_rejected(ocp):
    with pytest.raises(ValueError, match=r"penalty names \['goal'\] are also running"):
        _with_speed_penalty(ocp, name='goal')
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError, match="penalty 'speed': scale must be > 0"):
            _with_speed_penalty(ocp, scale=bad)


def test_running_features_are_dt_scaled_sums(task, ocp):
    traj = task.demonstration()
    phi = dict(zip(ocp.feature_names, ocp.features(traj)))
    x_ref = np.array([0.0, 5.0, 0.0, 0.0])
    expect_xreg = 0.05 * 0.5 * np.sum((traj.xs[:-1] - x_ref) ** 2)
    assert phi['running/xreg'] == pytest.approx(expect_xreg, rel=1e-12)
    assert phi['running/ureg'] == pytest.approx(0.05 * 0.5 * np.sum(traj.us ** 2), rel=1e-12)
    assert phi['terminal/xreg'] == pytest.approx(0.5 * np.sum((traj.xs[-1] - x_ref) ** 2))


def test_truncated_features(task, ocp):
    traj = task.demonstration()
    starts = [0, 10, 20]
    trunc = ocp.truncated_features(traj, starts)
    assert trunc.shape == (3, ocp.n_features)
    np.testing.assert_allclose(trunc[0], ocp.features(traj))
    run = slice(0, ocp.n_running)
    assert (np.diff(trunc[:, run], axis=0) <= 1e-15).all()      # suffixes only lose terms
    np.testing.assert_allclose(trunc[:, ocp.n_running:],
                               np.tile(trunc[0, ocp.n_running:], (3, 1)))


def test_oc_solution_features_equal_a_fresh_evaluation(task):
    """The OC callable keeps the per-knot values of its solution.

    They are the values a fresh evaluation gives, also after the problem was evaluated
    elsewhere in between.
    """
    ocp = task.make_ocp()
    demo = task.demonstration()
    traj = ocp.oc()(task.expert_weights, None)
    remembered = ocp.features(traj)
    ocp.features(demo)                                    # the problem's data now hold demo
    np.testing.assert_array_equal(ocp.features(traj), remembered)
    copy = Trajectory(xs=traj.xs, us=traj.us, dt=traj.dt)   # not the remembered object
    np.testing.assert_allclose(ocp.features(copy), remembered, rtol=1e-12, atol=0)


@pytest.mark.parametrize('task_name', ['pm1', 'kuka'])
def test_solution_cost_and_values_are_those_of_the_returned_trajectory(task_name):
    """A converged solve takes its cost and per-knot values from the solver's last evaluation.

    It does so instead of evaluating again; a capped one evaluates again. Both must describe
    the trajectory returned, as a fresh evaluation of a copy of it does.
    """
    task = get_task(task_name)
    ocp = task.make_ocp()
    solve = ocp.oc(tol=1e-6)
    rng = np.random.default_rng(3)
    converged = set()
    for max_iter in (100, 1, 2, 100, 1):
        w = task.expert_weights * rng.uniform(0.2, 5.0, ocp.n_features)
        sol = ocp.solve(w, max_iter=max_iter, tol=1e-6)
        converged.add(sol.converged)
        copy = Trajectory(xs=sol.trajectory.xs, us=sol.trajectory.us, dt=sol.trajectory.dt)
        assert sol.cost == pytest.approx(w @ ocp.features(copy), rel=1e-12)
        traj = solve(w, None)
        remembered = ocp.features(traj)
        copy = Trajectory(xs=traj.xs, us=traj.us, dt=traj.dt)
        np.testing.assert_allclose(ocp.features(copy), remembered, rtol=1e-12, atol=0)
    assert converged == {True, False}


def test_weights_are_set_in_place(ocp, task):
    problem, model = ocp.problem, ocp.problem.runningModels[0]
    traj = task.demonstration()
    w = np.ones(ocp.n_features)
    w[2] = 3.0
    ocp.set_weights(w)
    assert ocp.problem is problem and ocp.problem.runningModels[0] is model
    assert model.differential.costs.costs['ureg'].weight == 3.0
    np.testing.assert_array_equal(ocp.weights, w)
    assert problem.calc(list(traj.xs), list(traj.us)) == pytest.approx(
        w @ ocp.features(traj), rel=1e-10)


def test_warm_start_needs_fewer_iterations(ocp, task):
    w = task.expert_weights                 # the obstacle is active: a nonlinear problem
    cold = ocp.solve(w, tol=1e-6)
    w2 = w * np.linspace(0.8, 1.2, w.size)
    warm = ocp.solve(w2, init=cold.trajectory, tol=1e-6)
    ocp.reset_warm_start()
    cold2 = ocp.solve(w2, tol=1e-6)
    assert warm.converged and cold2.converged
    assert warm.iterations < cold2.iterations
    assert warm.feedback_gains.shape == (ocp.horizon, ocp.nu, ocp.ndx)


@pytest.mark.parametrize('w, words', [
    (np.array([1, 1, 1, -1, 1, 1, 1.0]), 'negative for .*running/obstacle_0'),
    (np.array([1, np.nan, 1, 1, 1, 1, 1.0]), 'NaN or infinite for .*running/xreg'),
    (np.ones(3), 'expected 7 weights'),
])
def test_bad_weights_raise(ocp, w, words):
    with pytest.raises(InvalidWeightsError, match=words):
        ocp.set_weights(w)


def test_weights_by_name(ocp):
    named = dict(zip(ocp.feature_names, range(7)))
    np.testing.assert_array_equal(ocp.weights_from_dict(named), np.arange(7.0))
    with pytest.raises(InvalidWeightsError, match='missing'):
        ocp.weights_from_dict({'running/goal': 1.0})


def test_diverging_solver_raises(ocp):
    w = np.ones(ocp.n_features)
    w[0] = np.finfo(float).max
    with pytest.raises(SolverDivergedError, match='non-finite'):
        ocp.solve(w)


def test_features_reject_foreign_trajectories(ocp, task):
    traj = task.demonstration()
    from moirl_ros.core.demo import Trajectory
    with pytest.raises(InvalidDemonstrationError, match='dt'):
        ocp.features(Trajectory(xs=traj.xs, us=traj.us, dt=0.01))


def test_solver_limits_out_of_range_are_named(ocp):
    from moirl_ros.core.errors import InvalidOptionsError
    with pytest.raises(InvalidOptionsError, match=r'max_iter must be an integer >= 0, got -1'):
        ocp.solve(max_iter=-1)
    with pytest.raises(InvalidOptionsError, match=r'max_iter must be an integer >= 0, got 2.5'):
        ocp.solve(max_iter=2.5)
    with pytest.raises(InvalidOptionsError, match=r'tol must be a finite number > 0, got nan'):
        ocp.solve(tol=float('nan'))
