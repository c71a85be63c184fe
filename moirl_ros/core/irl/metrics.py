"""How good learned weights are: cost ratio, feature distance, rollouts, generalisation.

These use the task's hidden expert weights, so they are for scoring only; no learner calls
them. Shared by MO-IRL, the baselines, the Kuka task and the bench scripts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidWeightsError, MoirlError

#: SQP settings of evaluation rollouts: cold start, tolerance per unit of max(w).
ROLLOUT_TOL = 1e-6
ROLLOUT_MAX_ITER = 300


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
    """SQP solve with the given weights from x0, scored by the task: cold (x0 held still,
    zero controls) or warm-started from ``init`` (e.g. the demonstration)."""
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
            than the demonstration's (README: local optima and joint limits); this one tells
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
