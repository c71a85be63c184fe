"""MO-IRL on real Crocoddyl: the step objective, PM1 learned, blind learner, bad inputs."""

import dataclasses

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   InvalidWeightsError, LearningFinishedError, MoirlError,
                                   SolverDivergedError)
from moirl_ros.core.irl import MoIrl, moirl, MoIrlOptions
from moirl_ros.core.irl.metrics import cost_ratio, evaluate, time_to_usable
from moirl_ros.core.irl.moirl import (box_vertex_step, lbfgsb_step, step_objective,
                                      subset_starts, subset_weights)
from moirl_ros.core.tasks import get_task
from moirl_ros.core.tasks.pointmass import PointMassTask
import numpy as np
import pytest


@pytest.fixture(scope='module')
def task():
    return get_task('pm1')


@pytest.fixture(scope='module')
def demo(task):
    return task.demonstration()


@pytest.fixture(scope='module')
def learned(task, demo):
    return moirl(demo, features=task.make_ocp(), rng=np.random.default_rng(0))


def test_step_objective_gradient_matches_finite_differences():
    rng = np.random.default_rng(3)
    diffs = rng.normal(scale=5.0, size=(4, 3, 6))
    mask = np.ones((4, 3), dtype=bool)
    mask[1, 2] = False
    theta = rng.uniform(0.2, 1.0, 4)
    v = rng.uniform(0, 1, 6)
    value, grad = step_objective(v, diffs, mask, theta)
    eps = 1e-6
    fd = [(step_objective(v + eps * e, diffs, mask, theta)[0]
           - step_objective(v - eps * e, diffs, mask, theta)[0]) / (2 * eps) for e in np.eye(6)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
    # log-sum-exp: huge gamma (w . A << 0) neither overflows nor loses the value.
    big, _ = step_objective(np.full(6, 1e3), -np.abs(diffs), mask, theta)
    assert np.isfinite(big) and big > 1e3


def test_one_sample_step_is_the_box_vertex_lbfgsb_finds():
    """With one sample and no regularisation the step is the box vertex L-BFGS-B finds.

    It is the vertex of the step box that maximises dw . A: L-BFGS-B converges to exactly it
    (the exact step replaces it there).
    """
    rng = np.random.default_rng(5)
    for _ in range(20):
        n = 37
        w = 10.0 ** rng.uniform(-4, 0, n)
        diff = rng.normal(scale=1e-2, size=n) * (rng.uniform(size=n) < 0.8)
        p_ub, q_ub = 3.0 * w, 0.25 * w
        vertex = box_vertex_step(diff, p_ub, q_ub)
        lbfgsb = lbfgsb_step(w, diff[None, None], np.ones((1, 1), dtype=bool), np.ones(1),
                             p_ub=p_ub, q_ub=q_ub, l1=0.0, l2=0.0, max_iter=200, gtol=1e-8)
        np.testing.assert_allclose(vertex, lbfgsb, rtol=1e-9, atol=1e-15)
        assert vertex[diff == 0].tolist() == [0.0] * int((diff == 0).sum())
    # An unbounded increase along A > 0 has no vertex: the caller falls back to L-BFGS-B.
    assert box_vertex_step(np.array([1.0, -1.0]), np.array([np.inf, 1.0]), np.ones(2)) is None
    assert box_vertex_step(np.array([-1.0, 0.0]), np.array([np.inf, 1.0]),
                           np.ones(2)).tolist() == [-1.0, 0.0]


def test_subsets_and_theta():
    starts = subset_starts(30, 3)
    np.testing.assert_array_equal(starts, [0, 10, 20])
    np.testing.assert_allclose(subset_weights(30, starts), [1.0, 21 / 31, 11 / 31])
    assert subset_starts(30, 1).tolist() == [0]


def test_pm1_learned_to_target(task, demo, learned):
    assert learned.converged, learned.message
    ev = evaluate(task, learned.weights, rng=np.random.default_rng(0), n_rollouts=0, demo=demo)
    assert ev.cost_ratio <= 1.02
    assert ev.collisions == 0 and ev.goal_distance < 0.5
    rec = learned.history[-1]
    assert rec.iteration == learned.iterations and rec.oc_solves == learned.oc_solves
    assert set(learned.weights_by_name()) == set(task.make_ocp().feature_names)
    assert max(learned.normalized_weights().values()) == 1.0
    assert len(learned.samples[0]) == learned.iterations + 1      # tau_0 and one per step


def test_time_to_usable_needs_weights_that_stay_usable_up_to_the_returned_ones(
        task, demo, learned):
    """The time to usable needs weights that stay usable up to the returned ones.

    Usable weights (w*) and unusable ones (xreg alone: the point mass stays at its start) in a
    made-up history: the learner has learned from the first iteration of the usable run that
    ends with the returned weights, and never if the returned weights fail.
    """
    good = np.asarray(task.expert_weights, dtype=float)
    bad = np.zeros_like(good)
    bad[task.make_ocp().feature_names.index('running/xreg')] = 1.0

    def result(*weights):
        history = tuple(dataclasses.replace(learned.history[0], iteration=i + 1, weights=w,
                                            wall_time_s=1.0) for i, w in enumerate(weights))
        return dataclasses.replace(learned, weights=weights[-1], history=history,
                                   wall_time_s=0.5 + len(weights))

    # 0.5 s before the first iteration, 1 s each: usable from iteration 3, after 3.5 s.
    assert time_to_usable(task, result(good, bad, good, good), demo=demo) == (3.5, 3)
    assert time_to_usable(task, result(good, good, bad), demo=demo) == (None, None)
    assert time_to_usable(task, result(good), demo=demo, wall_time_s=2.0) == (2.0, 1)
    assert time_to_usable(task, learned, demo=demo)[1] == learned.iterations


def test_learner_inputs_hold_only_the_demonstration(task, demo, learned):
    """The learner run from a scene WITHOUT expert weights gives the identical result."""
    blind = PointMassTask(task.scene.without_expert())
    assert blind.expert_weights is None
    with pytest.raises(InvalidWeightsError):
        blind.demonstration()
    ocp = blind.make_ocp()
    assert not np.allclose(ocp.weights, task.expert_weights)
    plain = Trajectory(xs=np.array(demo.xs), us=np.array(demo.us), dt=demo.dt)
    res = moirl(plain, features=ocp, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(res.weights, learned.weights)
    assert res.oc_solves == learned.oc_solves


def test_stepper_continues_with_a_second_demonstration(task, demo, learned):
    records = []
    irl = MoIrl(learned.feature_names, rng=np.random.default_rng(0), callback=records.append)
    ocp = task.make_ocp()
    irl.add_demonstration(demo, features=ocp)
    while not irl.done:
        irl.step()
    np.testing.assert_array_equal(irl.weights, learned.weights)
    assert len(records) == learned.iterations
    with pytest.raises(LearningFinishedError):
        irl.step()
    # A second demonstration from another start: learning continues from current weights.
    other = task.make_ocp().solve(task.expert_weights, x0=[0.0, 6.0, 0.0, 0.0],
                                  tol=1e-8, max_iter=500).trajectory
    w_before = irl.weights
    irl.add_demonstration(other, features=ocp)
    assert not irl.done and irl.n_demonstrations == 2
    first = irl.step()
    np.testing.assert_allclose(first.weights - first.step, w_before)   # not restarted at w0
    res = irl.run()
    assert len(res.trajectories) == 2
    for d, traj in ((demo, res.trajectories[0]), (other, res.trajectories[1])):
        assert cost_ratio(ocp, task.expert_weights, traj, d) < 1.05


def test_same_seed_same_result(task, demo):
    opts = MoIrlOptions(w0_jitter=0.2)
    a = moirl(demo, features=task.make_ocp(), options=opts, rng=np.random.default_rng(5))
    b = moirl(demo, features=task.make_ocp(), options=opts, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.weights, b.weights)


def test_options_variants_and_validation():
    paper = MoIrlOptions.paper()
    assert (paper.window, paper.shrink_floor, paper.n_subsets) == (1, 0.0, 20)
    assert MoIrlOptions().ablation('no_subsampling').n_subsets == 1
    assert MoIrlOptions().ablation('no_regularization').l2 == 0.0
    none = MoIrlOptions().ablation('none')
    assert (none.n_subsets, none.l1, none.step_acceptance) == (1, 0.0, False)
    with pytest.raises(InvalidOptionsError, match='shrink_floor'):
        MoIrlOptions(shrink_floor=1.5)
    with pytest.raises(InvalidOptionsError, match='c1'):
        MoIrlOptions(c1=0.95)
    with pytest.raises(InvalidOptionsError, match='ablation'):
        MoIrlOptions().ablation('nothing')


@pytest.mark.parametrize('option, value, requirement', [
    ('w0', 0.0, '> 0'), ('max_iter', 0, '>= 1'), ('n_subsets', 0, '>= 1'), ('l1', -1.0, '>= 0'),
    ('l2', -1.0, '>= 0'), ('window', 0, '>= 1 or None'), ('shrink_floor', 1.0, 'in [0, 1)'),
    ('max_growth', 1.0, '> 1 or None'), ('upper_bound', 0.0, '> 0 or None'),
    ('c1', 1.5, 'in (0, 1)'), ('c2', 1e-5, 'in (c1, 1) = (0.0001, 1)'),
    ('alpha_factor', 1.0, 'in (0, 1)'), ('max_trials', 0, '>= 1'),
    ('m2_initial', 'zero', "'inf' or 'current'"), ('feature_tol', -1.0, '>= 0'),
    ('weight_tol', -1.0, '>= 0'), ('cost_gap_tol', -1.0, '>= 0 or None'),
    ('lbfgs_max_iter', 0, '>= 1'), ('lbfgs_gtol', 0.0, '> 0'), ('w0_jitter', -1.0, '>= 0'),
    ('unidentified_prior', 'mean', "None or 'family_max'"), ('stall_window', 0, '>= 1 or None'),
    ('stall_tol', 1.0, 'in [0, 1)'), ('stall_tol', float('nan'), 'in [0, 1)'),
])
def test_each_option_out_of_range_is_named_with_its_requirement_and_value(option, value,
                                                                          requirement):
    with pytest.raises(InvalidOptionsError) as info:
        MoIrlOptions(**{option: value})
    assert str(info.value) == f'MoIrlOptions: {option} must be {requirement}, got {value!r}'
    assert (info.value.option, info.value.requirement) == (option, requirement)
    assert info.value.value == value or np.isnan(value)


def test_bad_inputs_raise_package_errors(task, demo):
    ocp = task.make_ocp()
    names = ocp.feature_names
    with pytest.raises(InvalidWeightsError, match='negative'):
        MoIrl(names, weights0=-np.ones(len(names)))
    with pytest.raises(InvalidWeightsError, match='NaN'):
        MoIrl(names, weights0=np.full(len(names), np.nan))
    irl = MoIrl(names)
    xs = np.array(demo.xs)
    xs[4, 0] = np.nan
    with pytest.raises(InvalidDemonstrationError, match='NaN'):
        irl.add_demonstration(Trajectory(xs=xs, us=demo.us, dt=demo.dt), features=ocp)
    with pytest.raises(InvalidDemonstrationError, match='state dimension'):
        irl.add_demonstration(Trajectory(xs=demo.xs[:, :2], us=demo.us, dt=demo.dt),
                              features=ocp)
    with pytest.raises(InvalidDemonstrationError, match='control dimension'):
        irl.add_demonstration(Trajectory(xs=demo.xs, us=demo.us[:, :1], dt=demo.dt),
                              features=ocp)
    with pytest.raises(InvalidDemonstrationError, match='knots'):
        irl.add_demonstration(Trajectory(xs=demo.xs[:2], us=demo.us[:1], dt=demo.dt),
                              features=ocp)
    with pytest.raises(InvalidDemonstrationError, match='dt'):
        irl.add_demonstration(dataclasses.replace(demo, dt=0.1), features=ocp)

    def diverging(w, init):
        return Trajectory(xs=np.full(demo.xs.shape, np.nan), us=demo.us, dt=demo.dt)
    with pytest.raises(SolverDivergedError, match='diverged'):
        irl.add_demonstration(demo, features=ocp, oc=diverging)


def test_learner_arguments_of_the_wrong_kind_are_named_before_any_solve():
    from moirl_ros.core.irl import isirl, pi2irl
    task = get_task('pm1')
    demo, ocp = task.demonstration(), task.make_ocp()
    for learn in (moirl, isirl, pi2irl):
        with pytest.raises(InvalidOptionsError, match=r'options must be \w+Options, got dict'):
            learn(demo, features=ocp, options={'max_iter': 3})
        with pytest.raises(InvalidOptionsError, match=r'rng must be a numpy.random.Generator '
                           r'\(np.random.default_rng\(seed\)\), got int'):
            learn(demo, features=ocp, rng=0)
        with pytest.raises(InvalidOptionsError, match='callback must be callable, got int'):
            learn(demo, features=ocp, callback=3)
    with pytest.raises(InvalidWeightsError, match=r"feature names repeat: \['a'\]"):
        MoIrl(['a', 'a', 'b'])


def test_the_iteration_cap_counts_from_the_latest_demonstration():
    """A demonstration added to a learner that hit its cap gets max_iter iterations of its own.

    It used to get what was left: none.
    """
    task = get_task('pm1')
    demo = task.demonstration()
    options = MoIrlOptions(max_iter=2, cost_gap_tol=None, feature_tol=0.0, weight_tol=0.0)
    learner = MoIrl(task.make_ocp().feature_names, options=options)
    learner.add_demonstration(demo, features=task.make_ocp())
    learner.run()
    assert len(learner.history) == 2 and learner.message == 'iteration cap 2 reached'
    learner.add_demonstration(demo, features=task.make_ocp())
    learner.run()
    assert len(learner.history) == 4 and learner.message == 'iteration cap 2 reached'


def test_relative_m1_does_not_fall_when_every_weight_shrinks_alike():
    """Eq. 'm1' falls as c^2 under w -> c w, which changes no OC solution; relative m1 does not.

    The relative m1's slope along a step matches finite differences.
    """
    task = get_task('pm1')
    demo = task.demonstration()
    for relative in (False, True):
        learner = MoIrl(task.make_ocp().feature_names,
                        options=MoIrlOptions(relative_m1=relative))
        learner.add_demonstration(demo, features=task.make_ocp())
        w = learner.weights * np.linspace(1.0, 3.0, learner.n)
        phis = [d.phi for d in learner._demos]
        m1 = learner._merits(w, phis)[0]
        shrunk = learner._merits(0.5 * w, phis)[0]
        assert shrunk == pytest.approx(m1 if relative else 0.25 * m1, rel=1e-12)
        dw = np.random.default_rng(1).normal(size=learner.n) * w
        h = 1e-6
        numeric = (learner._merits(w + h * dw, phis)[0]
                   - learner._merits(w - h * dw, phis)[0]) / (2 * h)
        assert learner._dm1(w, dw, phis) == pytest.approx(numeric, rel=1e-5)


@pytest.fixture(scope='module')
def imperfect_take():
    """PM3's demonstration with its controls at 70 %: a take that is no optimum of any weighting.

    Its states no longer follow from its controls, so no weighting's OC solution matches it.
    """
    task = get_task('pm3')
    demo = task.demonstration()
    return task, Trajectory(xs=demo.xs, us=0.7 * demo.us, dt=demo.dt)


def test_the_stall_test_ends_an_imperfect_take_at_its_best_attainable_match(imperfect_take):
    """Without the stall test the take runs to the cap; with it, learning ends by its own test.

    The test only ends learning: the iterations until then are those of the run without it.
    """
    task, take = imperfect_take
    options = task.irl_options()
    assert (options.stall_window, options.stall_tol) == (4, 0.15) == (
        MoIrlOptions().stall_window, MoIrlOptions().stall_tol)
    stalled = moirl(take, features=task.make_ocp(), options=options,
                    rng=np.random.default_rng(0))
    capped = moirl(take, features=task.make_ocp(), options=options.replace(stall_window=None),
                   rng=np.random.default_rng(0))
    assert (capped.stop_test, capped.converged) == ('cap', False)
    assert capped.message == 'iteration cap 30 reached'
    assert (stalled.stop_test, stalled.converged) == ('stall', True)
    assert stalled.message.startswith('converged: best attainable match, the best feature '
                                      'distance ')
    assert stalled.message.endswith('fell by less than 0.15 of their values over the last 4 '
                                    'iterations')
    assert stalled.iterations < capped.iterations
    for a, b in zip(stalled.history, capped.history):
        np.testing.assert_array_equal(a.weights, b.weights)
    # The test's own condition holds at the stop: neither best fell by 15 % in 4 iterations.
    bests = np.minimum.accumulate([[r.feature_distance, abs(r.cost_gap)]
                                   for r in stalled.history], axis=0)
    assert (bests[-1] >= 0.85 * bests[-5]).all()
    assert not (bests[-2] >= 0.85 * bests[-6]).all()


def test_the_result_says_which_test_stopped_learning(task, demo, learned):
    """cost_gap, cap and no_step on PM1; the paper's options have no stall test."""
    assert learned.stop_test == 'cost_gap' and learned.message.startswith('converged: cost gap')
    capped = moirl(demo, features=task.make_ocp(), rng=np.random.default_rng(0),
                   options=MoIrlOptions(max_iter=1, cost_gap_tol=None))
    assert (capped.stop_test, capped.message) == ('cap', 'iteration cap 1 reached')
    assert MoIrlOptions.paper().stall_window is None
    learner = MoIrl(task.make_ocp().feature_names)
    assert learner.stop_test == ''
    learner.add_demonstration(demo, features=task.make_ocp())
    learner.stop('solve failed')
    assert (learner.stop_test, learner.result().stop_test) == ('stopped', 'stopped')
    with pytest.raises(MoirlError, match="unknown stop test 'soon'"):
        learner.stop('x', test='soon')
    # A new demonstration starts the stall test afresh, as it does the cap.
    learner.add_demonstration(demo, features=task.make_ocp())
    assert learner.stop_test == '' and not learner.done
