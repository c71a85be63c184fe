"""The one place the command line (and scripts) drive the core from.

Each CLI subcommand is a thin wrapper over a function here. Add algorithms to ALGORITHMS
(``name -> callable(demo, *, features, rng, callback) -> IrlResult``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable
import warnings

from moirl_ros.core.demo import DEFAULT_MIN_KNOTS, MAX_KNOTS, Trajectory
from moirl_ros.core.errors import (InvalidDemonstrationError, InvalidOptionsError,
                                   InvalidSceneError, MoirlError)
from moirl_ros.core.irl.isirl import isirl, IsIrlOptions
from moirl_ros.core.irl.metrics import evaluate, Evaluation
from moirl_ros.core.irl.moirl import moirl, MoIrlOptions
from moirl_ros.core.irl.pi2 import pi2irl, Pi2IrlOptions
from moirl_ros.core.irl.result import IrlResult, IterationRecord
from moirl_ros.core.tasks import ARM_TASKS, get_task
import numpy as np


def _mo(demo, *, features, rng, callback, options=None):
    return moirl(demo, features=features, rng=rng, callback=callback, options=options)


def _pi2(demo, *, features, rng, callback, options=None):
    return pi2irl(demo, features=features, rng=rng, callback=callback, options=options)


def _is(demo, *, features, rng, callback, options=None):
    return isirl(demo, features=features, rng=rng, callback=callback, options=options)


#: name -> learner; every learner sees only the demonstration and a neutral feature OCP.
ALGORITHMS: dict[str, Callable[..., IrlResult]] = {'mo': _mo, 'pi2': _pi2, 'is': _is}

#: The paper bounds the weights by 1 for all approaches on the Kuka (Sec. IV-B): the
#: baselines' default there (MO-IRL's options are its own).
BASELINE_UPPER_BOUNDS = {'kuka': 1.0, 'kuka_changed': 1.0}


#: MO-IRL presets of :func:`learn` (``moirl learn --method``): the task's measured best, or
#: the paper's Algorithm 1 with its setting for the task.
METHODS = ('default', 'paper')


def baseline_options(algorithm: str, task_name: str):
    """Return the default options of a baseline ('pi2' | 'is') on a task, or None for 'mo'.

    Both baselines fix the control weight at w0 (path-integral IRL takes the control cost as
    known; it pins the scale of w). Under the Kuka's bound w <= 1 that caps every other
    weight at 1 / w0 = 100 times the control weight, while the Kuka's trade-offs span 1e4
    (goal against control): IS-IRL then learned costs that stop short of the goal through
    the pillar (ratio 1.4-4.2 over 6 expert weightings, bench/bench_baselines.py
    --experts, in the problem without joint limits). The bound already pins the scale (the
    MaxEnt likelihood grows with it), so IS-IRL fixes nothing there: ratio 0.90-1.21 without
    the limits, as the paper's IS-IRL, but by leaving them. With the limits neither setting
    succeeds on any of the 6 (median ratio 2.04 free, 1.95 fixed on kuka; 1.65 and 2.22 on
    kuka_changed). PI2-IRL keeps the fixed control weight: free, its single fit was worse
    still (ratio 15-151 against 1.7-44 without the limits, 16 against 2.1 with them).
    """
    bound = BASELINE_UPPER_BOUNDS.get(task_name)
    if algorithm == 'pi2':
        return Pi2IrlOptions(upper_bound=bound)
    if algorithm == 'is':
        return IsIrlOptions(upper_bound=bound, **({} if bound is None else {'fixed': ()}))
    return None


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
        """Return the figures of the table, with the keys documented for ``--json``.

        ``robot``, ``joint_limit_violation`` and ``joint_limit_scale`` are None without a
        robot.
        """
        ev = self.evaluation
        robot = getattr(self.task, 'robot', None)
        return {
            'task': self.task.name,
            'robot': None if robot is None else robot.name,
            'algorithm': self.algorithm,
            'iterations': self.result.iterations,
            'oc_solves': self.result.oc_solves,
            'wall_time_s': self.wall_time_s,
            'cost_ratio': ev.cost_ratio,
            'feature_distance': ev.feature_distance,
            'goal_distance': ev.goal_distance,
            'demonstration_goal_distance': self.task.goal_distance(self.demonstration),
            'collisions': ev.collisions,
            'joint_limit_violation': ev.limit_violation if robot is not None else None,
            'joint_limit_scale': getattr(self.task, 'joint_limits', None),
            'guided_cost_ratio': ev.guided_cost_ratio,
            'guided_collisions': ev.guided.collisions,
            'generalization_success_rate': ev.generalization_success_rate,
            'converged': self.result.converged,
            'message': self.result.message,
            'weights': self.result.weights_by_name(),
            'normalized_weights': self.result.normalized_weights(),
        }


def learn(task_name: str, *, scene: str | None = None, seed: int = 0, algorithm: str = 'mo',
          options: MoIrlOptions | None = None, n_rollouts: int = 8,
          callback: Callable[[IterationRecord], None] | None = None,
          joint_limits: bool = True, method: str = 'default',
          obstacle_features: str | None = None) -> LearnReport:
    """Make the task's demonstration, learn from it, score the learned weights.

    Args:
        task_name: a registered task ('pm1', ...).
        scene: optional scene file replacing the built-in scene.
        seed: seeds the learner's np.random.Generator and, in a generator of its own, the
            generalisation starts (the same for every algorithm).
        algorithm: a key of ALGORITHMS.
        options: learner options (MoIrlOptions, Pi2IrlOptions, IsIrlOptions); default the
            algorithm's, with the paper's weight bound for the baselines on the Kuka.
        n_rollouts: generalisation rollouts from other starts.
        callback: progress, one IterationRecord per iteration.
        joint_limits: False solves an arm task without its joint-limit penalty, as the paper
            does (its demonstration too).
        method: MO-IRL's preset when options is None: 'default' (the task's measured best)
            or 'paper' (the paper's Algorithm 1 with its setting for the task,
            ``task.irl_options('paper')``).
        obstacle_features: an arm task's obstacle feature layout, 'per_link' or 'per_pair'
            (the paper's); None keeps the task's (per_link unless the scene file says).

    Raises:
        InvalidOptionsError: unknown algorithm or method, method 'paper' with another
            algorithm than 'mo' or with options, joint_limits=False or obstacle_features on
            a task without a robot.
    """
    if algorithm not in ALGORITHMS:
        raise InvalidOptionsError(f'unknown algorithm {algorithm!r}; known {list(ALGORITHMS)}')
    if method not in METHODS:
        raise InvalidOptionsError(f'unknown method {method!r}; known {list(METHODS)}')
    if method != 'default' and (algorithm != 'mo' or options is not None):
        raise InvalidOptionsError(f'method {method!r} is a preset of MO-IRL (algorithm mo, '
                                  'no options given)')
    task_options = {'scene': scene} if scene else {}
    if obstacle_features is not None:
        if task_name not in ARM_TASKS:
            raise InvalidOptionsError(f'task {task_name!r} has no obstacle_features option: '
                                      f'it has no robot ({", ".join(ARM_TASKS)} have)')
        task_options['obstacle_features'] = obstacle_features
    if not joint_limits:
        if task_name not in ARM_TASKS:
            raise InvalidOptionsError(f'task {task_name!r} has no joint limits to leave out: '
                                      f'it has no robot ({", ".join(ARM_TASKS)} have)')
        task_options['joint_limits'] = None
    task = get_task(task_name, **task_options)
    demo = task.demonstration()
    rng = np.random.default_rng(seed)
    # The learner's OCP is a fresh one with neutral weights: the expert's never reach it.
    features = task.make_ocp()
    if options is None:
        options = baseline_options(algorithm, task_name)
    if options is None and algorithm == 'mo':
        options = task.irl_options(method)  # the task's measured-best or the paper's preset
    kwargs = {'options': options} if options is not None else {}
    t0 = time.perf_counter()
    result = ALGORITHMS[algorithm](demo, features=features, rng=rng, callback=callback,
                                   **kwargs)
    wall = time.perf_counter() - t0
    # Its own generator: every algorithm is scored from the same generalisation starts,
    # whatever its learner drew.
    ev = evaluate(task, result.weights, rng=np.random.default_rng(seed), n_rollouts=n_rollouts,
                  demo=demo)
    return LearnReport(task=task, algorithm=algorithm, demonstration=demo, result=result,
                       evaluation=ev, wall_time_s=wall)


def _check_scene_of_demonstrations(task, messages, scene_file) -> None:
    """Raise InvalidSceneError unless every demonstration was recorded in the scene of ``task``.

    The scene is its robot, goal and boxes; the start may differ. Scored in another scene, the
    cost ratio would compare the learned weights against the wrong expert, feature by
    feature.
    """
    from moirl_ros import conversions
    from moirl_ros.robots.model import canonical_robot_name
    expected = conversions.scene_from_msg(conversions.scene_to_msg(task.scene))
    for message in messages:
        try:
            recorded = conversions.scene_from_msg(message.scene)
        except MoirlError:
            continue        # a malformed scene: the learner rejects the demonstration itself
        if (canonical_robot_name(recorded.robot_name)
                != canonical_robot_name(expected.robot_name)):
            raise InvalidSceneError(
                f'--scene {scene_file}: scene {task.scene.name!r} has robot '
                f'{expected.robot_name!r}, but demonstration {message.id!r} was recorded on '
                f"{recorded.robot_name!r}; its joints would be read as the other robot's")
        same = conversions.scenes_equal(
            dataclasses.replace(recorded, start=expected.start,
                                joint_names=expected.joint_names), expected, atol=1e-6)
        if not same:
            raise InvalidSceneError(
                f'--scene {scene_file}: scene {task.scene.name!r} has other boxes or another '
                f'goal than scene {recorded.name!r} of demonstration {message.id!r}; the cost '
                'ratio would score the learned weights in a scene they were not learned in')


def learn_bag(bag, *, topic: str = '/moirl/demonstration', task_name: str = 'kuka',
              scene: str | None = None, seed: int = 0, n_rollouts: int = 8,
              min_knots: int = DEFAULT_MIN_KNOTS, max_knots: int = MAX_KNOTS,
              callback: Callable[[IterationRecord], None] | None = None,
              on_rejected: Callable[[str, MoirlError], None] | None = None) -> LearnReport:
    """Learn from the demonstrations in a rosbag2, offline, exactly as irl_node does online.

    As irl_node, a demonstration that does not fit (malformed, too short or long, another
    robot) is skipped and the others are learned from.

    Args:
        bag: rosbag2 directory (MCAP or sqlite3).
        topic: the moirl_msgs/Demonstration topic in it.
        task_name: task whose features and MO-IRL preset apply.
        scene: scene YAML with the hidden expert weights, to score against; default the
            scene of the last demonstration learned from, whose expert is unknown (the
            table's cost ratio is then NaN).
        seed: seeds the learner (same seed, same weights as irl_node's ``seed``).
        n_rollouts: generalisation rollouts from other starts.
        min_knots: fewest knots a demonstration may have (irl_node's ``min_knots``).
        max_knots: most knots a demonstration may have (irl_node's ``max_knots``).
        callback: progress, one IterationRecord per iteration.
        on_rejected: called with the id and the error of each skipped demonstration;
            default a warning.

    Raises:
        InvalidDemonstrationError: no demonstration in the bag could be learned from (the
            message names the first one's reason).
        InvalidOptionsError: min_knots or max_knots out of range.
    """
    from moirl_ros import bags, conversions
    from moirl_ros.learning import DemonstrationLearner

    # The learner first: it refuses a task or knot limits before the bag is read.
    learning = DemonstrationLearner(task=task_name, seed=seed, callback=callback,
                                    min_knots=min_knots, max_knots=max_knots)
    scored = get_task(task_name, scene=scene) if scene else None
    messages = bags.read_demonstrations(bag, topic=topic)
    if scored is not None:
        _check_scene_of_demonstrations(scored, messages, scene)
    t0 = time.perf_counter()
    learned, rejected = [], []
    for message in messages:
        try:
            trajectory = learning.add(message)
        except MoirlError as exc:
            rejected.append((message.id, exc))
            if on_rejected is None:
                warnings.warn(f'demonstration {message.id!r} skipped: {exc}', stacklevel=2)
            else:
                on_rejected(message.id, exc)
            continue
        if trajectory is not None:
            learned.append((message, trajectory))
    if not learned:
        first_id, first_exc = rejected[0]
        raise InvalidDemonstrationError(
            f'{bag}: none of the {len(messages)} demonstration(s) on {topic} could be learned '
            f'from; the first, {first_id!r}: {first_exc}')
    result = learning.run()
    wall = time.perf_counter() - t0
    last_message, demo = learned[-1]
    task = (scored if scored is not None
            else conversions.task_from_scene_msg(last_message.scene, task=task_name))
    rng = np.random.default_rng(seed)
    if task.expert_weights is None:
        # Score with the learned weights themselves: only the ratio needs the expert.
        task.expert_weights = result.weights
        ev = dataclasses.replace(evaluate(task, result.weights, rng=rng, n_rollouts=n_rollouts,
                                          demo=demo), cost_ratio=float('nan'),
                                 guided_cost_ratio=float('nan'))
        task.expert_weights = None
    else:
        ev = evaluate(task, result.weights, rng=rng, n_rollouts=n_rollouts, demo=demo)
    return LearnReport(task=task, algorithm='mo', demonstration=demo, result=result,
                       evaluation=ev, wall_time_s=wall)
