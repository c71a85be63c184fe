"""The one place the command line (and scripts) drive the core from.

Each CLI subcommand is a thin wrapper over a function here. Add algorithms to ALGORITHMS
(``name -> callable(demo, *, features, rng, callback) -> IrlResult``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.irl.metrics import Evaluation, evaluate
from moirl_ros.core.irl.moirl import MoIrlOptions, moirl
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.tasks import get_task


def _mo(demo, *, features, rng, callback, options=None):
    return moirl(demo, features=features, rng=rng, callback=callback, options=options)


#: name -> learner; every learner sees only the demonstration and a neutral feature OCP.
ALGORITHMS: dict[str, Callable[..., IrlResult]] = {'mo': _mo}


@dataclasses.dataclass(frozen=True)
class LearnReport:
    """Everything ``moirl learn`` shows."""

    task: object
    algorithm: str
    demonstration: Trajectory
    result: IrlResult
    evaluation: Evaluation
    wall_time_s: float

    def to_json(self) -> dict:
        """The figures of the table, with the keys documented for ``--json``."""
        ev = self.evaluation
        return {
            'task': self.task.name,
            'algorithm': self.algorithm,
            'iterations': self.result.iterations,
            'oc_solves': self.result.oc_solves,
            'wall_time_s': self.wall_time_s,
            'cost_ratio': ev.cost_ratio,
            'feature_distance': ev.feature_distance,
            'goal_distance': ev.goal_distance,
            'collisions': ev.collisions,
            'generalization_success_rate': ev.generalization_success_rate,
            'converged': self.result.converged,
            'message': self.result.message,
            'weights': self.result.weights_by_name(),
            'normalized_weights': self.result.normalized_weights(),
        }


def learn(task_name: str, *, scene: str | None = None, seed: int = 0, algorithm: str = 'mo',
          options: MoIrlOptions | None = None, n_rollouts: int = 8,
          callback: Callable[[IterationRecord], None] | None = None) -> LearnReport:
    """Make the task's demonstration, learn from it, score the learned weights.

    Args:
        task_name: a registered task ('pm1', ...).
        scene: optional scene file replacing the built-in scene.
        seed: seeds the np.random.Generator (learner and generalisation starts).
        algorithm: a key of ALGORITHMS.
        options: learner options (MO-IRL: MoIrlOptions).
        n_rollouts: generalisation rollouts from other starts.
        callback: progress, one IterationRecord per iteration.
    """
    if algorithm not in ALGORITHMS:
        raise InvalidOptionsError(f'unknown algorithm {algorithm!r}; known {list(ALGORITHMS)}')
    task = get_task(task_name, **({'scene': scene} if scene else {}))
    demo = task.demonstration()
    rng = np.random.default_rng(seed)
    # The learner's OCP is a fresh one with neutral weights: the expert's never reach it.
    features = task.make_ocp()
    kwargs = {'options': options} if options is not None else {}
    t0 = time.perf_counter()
    result = ALGORITHMS[algorithm](demo, features=features, rng=rng, callback=callback,
                                   **kwargs)
    wall = time.perf_counter() - t0
    ev = evaluate(task, result.weights, rng=rng, n_rollouts=n_rollouts, demo=demo)
    return LearnReport(task=task, algorithm=algorithm, demonstration=demo, result=result,
                       evaluation=ev, wall_time_s=wall)
