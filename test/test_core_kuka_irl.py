"""MO-IRL on the Kuka reach task (real Crocoddyl) and its option presets.

Also the prior for features one demonstration cannot identify.
"""

from moirl_ros import api
from moirl_ros.core.errors import InvalidOptionsError, InvalidWeightsError
from moirl_ros.core.irl import MoIrl, moirl, MoIrlOptions
from moirl_ros.core.irl.identifiability import (feature_families, feature_family,
                                                fill_unidentified, transfer_weights)
from moirl_ros.core.irl.metrics import evaluate
from moirl_ros.core.tasks import get_task
from moirl_ros.core.tasks import kuka
import numpy as np
import pytest


@pytest.fixture(scope='module')
def task():
    return get_task('kuka')


@pytest.fixture(scope='module')
def demo(task):
    return task.demonstration()


@pytest.fixture(scope='module')
def learned(task, demo):
    return moirl(demo, features=task.make_ocp(), options=task.irl_options(),
                 rng=np.random.default_rng(0))


# ---------------------------------------------------------------------------- the targets
def test_kuka_learned_to_the_targets(task, demo, learned):
    """Issue #4: cost ratio <= 1.10, and the learned rollout reaches the goal.

    The rollout from the demonstration's start reaches the goal (2 cm) without collision; the
    learner's weights are a local optimum it found.
    """
    # Algorithm 1 stops on convergence or when no step size is acceptable; not on the cap.
    assert 'iteration cap' not in learned.message
    ev = evaluate(task, learned.weights, rng=np.random.default_rng(0), n_rollouts=0,
                  demo=demo)
    assert ev.cost_ratio <= 1.10
    assert ev.collisions == 0
    assert ev.goal_distance < task.goal_tolerance == 0.02
    # Obstacle pairs the demonstration and the samples never activated carry the largest
    # learned obstacle weight of their phase (the 'family_max' prior), not w0.
    names = task.feature_names
    w = learned.weights
    run_obs = [i for i, n in enumerate(names) if n.startswith('running/obstacle_')]
    assert np.isclose(w[run_obs].max(), np.median(w[run_obs]))


def test_learned_rollout_keeps_to_the_demonstrations_optimum_within_the_limits(
        task, demo, learned):
    """w* re-solved from the learned cold rollout finds no cheaper optimum than the demonstration.

    Within the joint limits they are one. Without the limits the learned weights' rollout
    leaves a limit, and w* from there is over 10 % cheaper than the demonstration (the cost
    ratios below 1 of earlier stops).
    """
    ev = evaluate(task, learned.weights, rng=np.random.default_rng(0), n_rollouts=0,
                  demo=demo)
    assert ev.limit_violation == 0 and ev.guided.limit_violation == 0
    assert ev.guided.collisions == 0 and ev.guided_cost_ratio <= 1.10
    ocp = task.make_ocp()
    w_star = task.expert_weights
    again = ocp.solve(w_star, init=ev.rollout.trajectory, tol=task.demo_tol,
                      max_iter=task.demo_max_iter).trajectory
    assert ocp.cost(again, w_star) == pytest.approx(ocp.cost(demo, w_star), rel=1e-6)

    free = get_task('kuka', joint_limits=None)
    free_demo = free.demonstration()
    free_learned = moirl(free_demo, features=free.make_ocp(), options=free.irl_options(),
                         rng=np.random.default_rng(0))
    free_ev = evaluate(free, free_learned.weights, rng=np.random.default_rng(0),
                       n_rollouts=0, demo=free_demo)
    assert free.limit_violation(free_demo) == 0 and free_ev.limit_violation > 0.2
    free_ocp = free.make_ocp()
    cheaper = free_ocp.solve(w_star, init=free_ev.rollout.trajectory, tol=free.demo_tol,
                             max_iter=free.demo_max_iter).trajectory
    assert free_ocp.cost(cheaper, w_star) < 0.9 * free_ocp.cost(free_demo, w_star)
    assert task.limit_violation(cheaper) > 0.2


def test_paper_setting_is_one_option_away(task):
    paper = task.irl_options('paper')
    assert paper == kuka.PAPER_IRL_OPTIONS
    assert (paper.upper_bound, paper.window, paper.n_subsets, paper.l1, paper.l2,
            paper.shrink_floor) == (1.0, 1, 1, 0.0, 0.0, 0.0)
    default = task.irl_options()
    assert default == kuka.DEFAULT_IRL_OPTIONS
    assert default.upper_bound is None and default.unidentified_prior == 'family_max'
    # The generic hook (the point mass): MoIrlOptions() with the prior; the paper's method.
    pm = get_task('pm1')
    assert pm.irl_options() == MoIrlOptions(unidentified_prior='family_max')
    assert pm.irl_options('paper') == MoIrlOptions.paper()
    with pytest.raises(InvalidOptionsError, match='unknown MO-IRL variant'):
        task.irl_options('fast')
    with pytest.raises(InvalidOptionsError, match='unidentified_prior'):
        MoIrlOptions(unidentified_prior='mean')


def test_learn_uses_the_task_preset(monkeypatch):
    seen = {}

    def fake_mo(demo, *, features, rng, callback, options=None):
        seen['options'] = options
        raise RuntimeError('stop here')

    monkeypatch.setitem(api.ALGORITHMS, 'mo', fake_mo)
    with pytest.raises(RuntimeError, match='stop here'):
        api.learn('kuka', n_rollouts=0)
    assert seen['options'] == kuka.DEFAULT_IRL_OPTIONS


def test_first_step_is_fast_and_accepted(task, demo):
    """Online use (issue #5): the first iteration is accepted; its OC solve is warm."""
    ocp = task.make_ocp()
    learner = MoIrl(ocp.feature_names, options=task.irl_options())
    learner.add_demonstration(demo, features=ocp)
    record = learner.step()
    assert record.accepted and record.trials == 1 and record.oc_solves == 2


def test_one_learner_learns_one_cost_from_takes_of_two_speeds_and_paths(task):
    """Takes of 1.0 s from the start and 1.4 s from another start, learned one after the other.

    As irl_node learns them: each on its own problem (horizon), the second continuing from the
    weights of the first. The one weight vector learned is usable on each take: its cold
    rollout from the take's start, over the take's horizon, reaches the goal without
    collision, within the limits, at < 1.1 times the take's cost under the hidden weights.
    """
    from moirl_ros.core.irl.metrics import cost_ratio, rollout, usable
    other_start = task.rollout_starts(np.random.default_rng(0), 1)[0]
    takes = []
    for x0, horizon in ((task.x0, 100), (other_start, 140)):
        ocp = task.make_ocp(x0=x0, horizon=horizon)
        takes.append((ocp.solve(task.expert_weights, max_iter=task.demo_max_iter,
                                tol=task.demo_tol).trajectory, ocp))
    (a, _), (b, _) = takes
    assert (a.horizon, b.horizon) == (100, 140)
    assert np.abs(task.ee_positions(a)[50] - task.ee_positions(b)[70]).max() > 0.05
    learner = MoIrl(task.feature_names, options=task.irl_options(), rng=np.random.default_rng(0))
    for take, ocp in takes:
        learner.add_demonstration(take, features=ocp)
        result = learner.run()
        assert result.stop_test in ('cost_gap', 'stall', 'no_step'), result.message
    assert learner.n_demonstrations == 2 and len(result.trajectories) == 2
    for take, ocp in takes:
        main = rollout(task, ocp, result.weights, take.xs[0])
        ratio = cost_ratio(ocp, task.expert_weights, main.trajectory, take)
        assert usable(main, ratio), (ratio, main.goal_distance, main.collisions)


# ---------------------------------------------------------------------------- identifiability
NAMES = ('running/goal', 'running/obstacle_0', 'running/obstacle_1', 'running/obstacle_2',
         'terminal/goal', 'terminal/obstacle_0', 'terminal/obstacle_1')


def test_families_from_names():
    assert feature_family('running/obstacle_iiwa_link_4_pillar') == 'running/obstacle'
    assert feature_family('terminal/goal') == 'terminal/goal'
    fam = feature_families(NAMES)
    assert set(fam) == {'running/obstacle', 'terminal/obstacle'}   # singletons dropped
    np.testing.assert_array_equal(fam['running/obstacle'], [1, 2, 3])


def test_fill_gives_unidentified_features_the_family_max():
    fam = feature_families(NAMES)
    w = np.array([1.0, 0.3, 0.01, 0.01, 2.0, 0.01, 0.01])
    identified = np.array([True, True, True, False, True, False, False])
    out = fill_unidentified(w, identified, fam)
    # obstacle_2 unidentified -> max of the identified obstacles (0.3); the terminal family
    # has no identified member and stays; identified weights never change.
    np.testing.assert_array_equal(out, [1.0, 0.3, 0.01, 0.3, 2.0, 0.01, 0.01])
    assert w[3] == 0.01                                             # input not modified


def test_prior_leaves_the_likelihood_alone(task, demo):
    """With the prior, the weights differ only on features no trajectory activated.

    The step direction there is exactly zero (they are absent from eq. 'delta_w_reg').
    """
    ocp = task.make_ocp()
    learner = MoIrl(ocp.feature_names, options=task.irl_options())
    learner.add_demonstration(demo, features=ocp)
    learner.step()
    w = learner.weights
    active = learner._identified
    assert active.any() and not active.all()
    dw = learner.step_direction()
    np.testing.assert_array_equal(dw[~active], 0.0)
    for idx in feature_families(ocp.feature_names).values():
        known = idx[active[idx]]
        if known.size:
            np.testing.assert_allclose(w[idx[~active[idx]]], w[known].max())


def test_transfer_to_a_changed_scene():
    src = ('running/goal', 'running/obstacle_a', 'running/obstacle_b', 'terminal/goal')
    dst = ('running/goal', 'running/obstacle_c', 'running/obstacle_b', 'terminal/goal')
    w = np.array([1.0, 0.5, 0.2, 3.0])
    np.testing.assert_array_equal(transfer_weights(w, src, dst), [1.0, 0.5, 0.2, 3.0])
    np.testing.assert_array_equal(transfer_weights(w, src, dst, unmatched='index'),
                                  [1.0, 0.5, 0.2, 3.0])
    w2 = np.array([1.0, 0.2, 0.5, 3.0])
    np.testing.assert_array_equal(transfer_weights(w2, src, dst), [1.0, 0.5, 0.5, 3.0])
    np.testing.assert_array_equal(transfer_weights(w2, src, dst, unmatched='index'),
                                  [1.0, 0.2, 0.5, 3.0])
    with pytest.raises(InvalidWeightsError, match='no source feature'):
        transfer_weights(w, src, dst + ('running/xreg',))
    with pytest.raises(InvalidOptionsError):
        transfer_weights(w, src, dst, unmatched='mean')
