"""The task interface: a scene, its feature OCP, a demonstration and its task metrics."""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
import math

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidOptionsError, InvalidSceneError, InvalidWeightsError
from moirl_ros.core.ocp import FeatureOCP
import numpy as np


class Task(abc.ABC):
    """A learning task.

    The expert weights are hidden from the learner: they only make the demonstration and
    score results. A learner gets ``make_ocp()`` (neutral weights) and ``demonstration()``.

    Attributes:
        name: registry name, e.g. 'pm1'.
        expert_weights: (n_features,) hidden expert weights, or None when unknown (e.g. a
            recorded human demonstration).
    """

    name: str
    expert_weights: np.ndarray | None

    @abc.abstractmethod
    def make_ocp(self, *, x0=None, horizon: int | None = None) -> FeatureOCP:
        """Return a new FeatureOCP of the scene, with neutral (not expert) weights.

        Args:
            x0: start state; default the scene's.
            horizon: T; default the scene's (a recorded demonstration has its own length).
        """

    #: SQP tolerance and iteration cap of the demonstration's solve (tight: it is tau*).
    demo_tol: float = 1e-8
    demo_max_iter: int = 300

    def demonstration(self) -> Trajectory:
        """Return the demonstration, solved once with the expert weights to a tight tolerance.

        Raises:
            InvalidWeightsError: the task has no expert weights (e.g. a recorded scene).
        """
        if self.expert_weights is None:
            raise InvalidWeightsError(
                f'task {self.name} has no expert weights: it cannot make a demonstration')
        if getattr(self, '_demo', None) is None:
            sol = self.make_ocp().solve(self.expert_weights, max_iter=self.demo_max_iter,
                                        tol=self.demo_tol)
            self._demo = sol.trajectory
        return self._demo

    @abc.abstractmethod
    def goal_distance(self, traj: Trajectory) -> float:
        """Distance in m to the goal at the final knot."""

    @abc.abstractmethod
    def collisions(self, traj: Trajectory) -> int:
        """Return the number of knots in collision."""

    def limit_violation(self, traj: Trajectory) -> float:
        """Return how far (rad) the trajectory leaves the robot's joint position limits.

        At its worst knot; 0 within them, and for tasks without limits.
        """
        return 0.0

    @abc.abstractmethod
    def rollout_starts(self, rng: np.random.Generator, n: int) -> list[np.ndarray]:
        """Return n initial states other than the demonstration's, for generalisation rollouts."""

    #: A final goal distance below this (m) counts as reaching the goal.
    goal_tolerance: float = 0.5

    def success(self, traj: Trajectory) -> bool:
        """Tell whether the goal was reached without collision or leaving the joint limits.

        Reached: within goal_tolerance; no knot may be in collision or outside the joint
        limits.
        """
        return (self.goal_distance(traj) < self.goal_tolerance and self.collisions(traj) == 0
                and self.limit_violation(traj) == 0)

    #: Names accepted by :meth:`irl_options`.
    IRL_VARIANTS = ('default', 'paper')

    def irl_options(self, variant: str = 'default'):
        """MO-IRL options for this task.

        Args:
            variant: 'default' (the measured best for the task) or 'paper' (the paper's
                setting for the task). Tasks override this; the generic ones are
                ``MoIrlOptions(unidentified_prior='family_max')`` (bench/bench_kuka_learn.py:
                point-mass generalisation PM2 0/8 -> 5/8, PM3 2/8 -> 8/8 rollouts from other
                starts, PM1-PM3 cost ratios unchanged) and ``MoIrlOptions.paper()``.

        Returns:
            MoIrlOptions.

        Raises:
            InvalidOptionsError: unknown variant.
        """
        from moirl_ros.core.irl.moirl import MoIrlOptions   # lazy: keeps base.py light
        if variant not in self.IRL_VARIANTS:
            raise InvalidOptionsError(f'unknown MO-IRL variant {variant!r} for task '
                                      f'{self.name}; known {self.IRL_VARIANTS}')
        if variant == 'paper':
            return MoIrlOptions.paper()
        return MoIrlOptions(unidentified_prior='family_max')


def expert_weights_by_name(weights: Mapping, names: Sequence[str]) -> dict[str, float]:
    """Return a scene file's expert weights, validated, in feature order.

    Raises:
        InvalidSceneError: a name that is no feature, a feature without a weight, or a
            weight that is not a finite number >= 0 (all are faults of the scene file).
    """
    unknown = sorted(set(weights) - set(names), key=str)  # a file's keys: not only strings
    missing = [n for n in names if weights.get(n) is None]
    if unknown or missing:
        raise InvalidSceneError(f'expert_weights: unknown {unknown}, missing {missing}')
    out = {}
    for name in names:
        value = weights[name]
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise InvalidSceneError(f'expert weight {name} is not a number') from exc
        if not (math.isfinite(v) and v >= 0):
            raise InvalidSceneError(f'expert weight {name} must be >= 0, got {value!r}')
        out[name] = v
    return out
