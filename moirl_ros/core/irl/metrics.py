"""How good learned weights are: cost ratio, feature distance, rollouts, generalisation.

These use the task's hidden expert weights, so they are for scoring only; no learner calls
them. Shared by MO-IRL, the baselines, the Kuka task and the bench scripts.
"""

from __future__ import annotations

import dataclasses

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidWeightsError, MoirlError
import numpy as np

#: SQP settings of evaluation rollouts: cold start, tolerance per unit of max(w).
ROLLOUT_TOL = 1e-6
ROLLOUT_MAX_ITER = 300

#: A learned cost is usable when its cold rollout succeeds (Task.success) at a cost ratio
#: below this (the success measure of ../shared/FINDINGS.md and the bench scripts).
USABLE_COST_RATIO = 1.1


def cost_ratio(features, expert_weights, traj: Trajectory, demo: Trajectory) -> float:
    """w* . Phi(traj) / w* . Phi(demo): how much worse traj is under the expert's cost."""
    w = np.asarray(expert_weights, dtype=float)
    den = float(w @ features.features(demo))
    if not den > 0:
        raise InvalidWeightsError(f'expert cost of the demonstration is {den}, not > 0')
    return float(w @ features.features(traj)) / den


def feature_distance(phi_star: np.ndarray, phi: np.ndarray) -> float:
    """||Phi* - Phi|| / ||Phi*|| (raw features)."""
    phi_star = np.asarray(phi_star, dtype=float)
    norm = float(np.linalg.norm(phi_star))
    diff = float(np.linalg.norm(phi_star - np.asarray(phi, dtype=float)))
    return diff / norm if norm > 0 else diff


@dataclasses.dataclass(frozen=True)
class Rollout:
    """An OC solution with learned weights from one start, scored by the task."""

    start: np.ndarray
    trajectory: Trajectory
    goal_distance: float
    collisions: int
    limit_violation: float
    success: bool
    converged: bool


def rollout(task, ocp, weights, x0, *, init: Trajectory | None = None) -> Rollout:
    """Solve with SQP under the given weights from x0, scored by the task.

    Cold (x0 held still, zero controls) or warm-started from ``init`` (e.g. the
    demonstration).
    """
    w = ocp.check_weights(weights)
    ocp.reset_warm_start()
    sol = ocp.solve(w, x0=x0, init=init, tol=max(ROLLOUT_TOL * float(np.max(w)), 1e-12),
                    max_iter=ROLLOUT_MAX_ITER)
    traj = sol.trajectory
    return Rollout(start=np.asarray(x0, dtype=float).copy(), trajectory=traj,
                   goal_distance=task.goal_distance(traj), collisions=task.collisions(traj),
                   limit_violation=task.limit_violation(traj), success=task.success(traj),
                   converged=sol.converged)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Scores of learned weights on a task.

    Attributes:
        cost_ratio: w* . Phi_learned / w* . Phi* from the demonstration's start.
        feature_distance: ||Phi* - Phi_learned|| / ||Phi*||.
        goal_distance: m, final distance to the goal from the demonstration's start.
        collisions: knots in collision from the demonstration's start.
        limit_violation: rad, how far that rollout leaves the joint limits (0: within).
        rollout: that rollout.
        guided_cost_ratio: the same ratio for the solve warm-started from the demonstration
            (as mpc_node plans by default). The cold rollout may find another local optimum
            than the demonstration's (docs/design/joint_limits.md); this one tells
            whether the weights explain the demonstration where it went.
        guided: that rollout.
        generalization: rollouts from other starts.
        generalization_success_rate: share of them reaching the goal without collision,
            within the joint limits.
    """

    cost_ratio: float
    feature_distance: float
    goal_distance: float
    collisions: int
    limit_violation: float
    rollout: Rollout
    guided_cost_ratio: float
    guided: Rollout
    generalization: tuple[Rollout, ...]
    generalization_success_rate: float


def evaluate(task, weights, *, rng: np.random.Generator, n_rollouts: int = 8,
             demo: Trajectory | None = None) -> Evaluation:
    """Score weights on a task (uses the task's expert weights).

    Args:
        task: a Task with expert_weights.
        weights: (n_features,) learned weights.
        rng: draws the generalisation starts.
        n_rollouts: number of other starts (>= 0).
        demo: the demonstration (default task.demonstration()).
    """
    if task.expert_weights is None:
        raise MoirlError(f'task {task.name} has no expert weights to score against')
    demo = task.demonstration() if demo is None else demo
    ocp = task.make_ocp(horizon=demo.horizon)
    main = rollout(task, ocp, weights, demo.xs[0])
    guided = rollout(task, ocp, weights, demo.xs[0], init=demo)
    others = tuple(rollout(task, ocp, weights, x0) for x0 in task.rollout_starts(rng, n_rollouts))
    rate = float(np.mean([r.success for r in others])) if others else float('nan')
    return Evaluation(
        cost_ratio=cost_ratio(ocp, task.expert_weights, main.trajectory, demo),
        feature_distance=feature_distance(ocp.features(demo), ocp.features(main.trajectory)),
        goal_distance=main.goal_distance, collisions=main.collisions,
        limit_violation=main.limit_violation, rollout=main,
        guided_cost_ratio=cost_ratio(ocp, task.expert_weights, guided.trajectory, demo),
        guided=guided,
        generalization=others, generalization_success_rate=rate)


def usable(main: Rollout, ratio: float, *, max_cost_ratio: float = USABLE_COST_RATIO) -> bool:
    """Return whether learned weights do the task.

    They do when their cold rollout ``main`` from the demonstration's start succeeds (goal
    reached, no collision, within the joint limits) and costs less than ``max_cost_ratio``
    times the demonstration under w* (``ratio``).
    """
    return main.success and ratio < max_cost_ratio


def time_to_usable(task, result, *, demo: Trajectory, wall_time_s: float | None = None,
                   max_cost_ratio: float = USABLE_COST_RATIO) -> tuple[float | None, int | None]:
    """How long a learner took to learn a usable cost (see :func:`usable`).

    The learner has learned at the end of the first iteration from which its weights stay
    usable, the weights it returns included: a learner that returns sooner with a cost that
    fails the task has not learned faster (issue 4: PI2-IRL's one fit on the Kuka), nor has
    one that passed through usable weights and left them (IS-IRL on PM2). Weights are
    scored by their cold rollout from the demonstration's start, from the last iteration
    back.

    Args:
        task: the Task the learner learned (its expert weights score the rollouts).
        result: the learner's IrlResult; its history's per-iteration wall times.
        demo: the demonstration it learned from.
        wall_time_s: the whole learning time (default result.wall_time_s); what it has
            beyond the iterations' sum (the initial solve or samples) counts as before the
            first iteration.
        max_cost_ratio: as in :func:`usable`.

    Returns:
        (s, iteration): the learning time until the end of that iteration and its number
        (0 for a learner that returned before any iteration), or (None, None) if the
        returned weights are not usable.
    """
    if task.expert_weights is None:
        raise MoirlError(f'task {task.name} has no expert weights to score against')
    ocp = task.make_ocp(horizon=demo.horizon)
    scored: dict[bytes, bool] = {}

    def is_usable(weights) -> bool:
        key = np.asarray(weights, dtype=float).tobytes()
        if key not in scored:
            main = rollout(task, ocp, weights, demo.xs[0])
            ratio = cost_ratio(ocp, task.expert_weights, main.trajectory, demo)
            scored[key] = usable(main, ratio, max_cost_ratio=max_cost_ratio)
        return scored[key]

    history = result.history
    if not is_usable(result.weights):
        return None, None
    first = len(history)
    while first > 0 and is_usable(history[first - 1].weights):
        first -= 1
    total = result.wall_time_s if wall_time_s is None else wall_time_s
    if first == len(history):
        # Returned weights that no iteration ended with: usable once the learner returned.
        return total, history[-1].iteration if history else 0
    before = total - sum(r.wall_time_s for r in history)
    elapsed = before + sum(r.wall_time_s for r in history[:first + 1])
    return elapsed, history[first].iteration
