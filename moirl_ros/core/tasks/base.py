"""The task interface: a scene, its feature OCP, a demonstration and its task metrics."""

from __future__ import annotations

import abc

import numpy as np

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.ocp import FeatureOCP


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
    def make_ocp(self, *, x0=None) -> FeatureOCP:
        """A new FeatureOCP of the scene, with neutral (not expert) weights."""

    @abc.abstractmethod
    def demonstration(self) -> Trajectory:
        """The demonstration, solved with the expert weights to a tight tolerance."""

    @abc.abstractmethod
    def goal_distance(self, traj: Trajectory) -> float:
        """Distance in m to the goal at the final knot."""

    @abc.abstractmethod
    def collisions(self, traj: Trajectory) -> int:
        """Number of knots in collision."""

    @abc.abstractmethod
    def rollout_starts(self, rng: np.random.Generator, n: int) -> list[np.ndarray]:
        """n initial states other than the demonstration's, for generalisation rollouts."""

    #: A final goal distance below this (m) counts as reaching the goal.
    goal_tolerance: float = 0.5

    def success(self, traj: Trajectory) -> bool:
        """Reached the goal (goal_tolerance) without any knot in collision."""
        return self.goal_distance(traj) < self.goal_tolerance and self.collisions(traj) == 0
