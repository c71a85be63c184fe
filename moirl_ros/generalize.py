"""``moirl generalize``: learn in some random scenes, score the cost in scenes it never saw.

Per expert weighting (the nominal one, then log-normal perturbations of it): draw train and
test scenes (moirl_ros.core.scenes, seeded), learn one weight vector from K takes (expert
demonstrations) in the train scenes, then roll it out cold in every test scene. A test is
usable as in :func:`moirl_ros.core.irl.metrics.usable`: the test scene's task done (goal,
no collision, joint limits) at a cost ratio below 1.1 under that scene's expert. With
``in_scene`` each test scene's cost is learned from its own single take instead (no train
scenes): what learning in a scene never used for tuning gives.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Callable

from moirl_ros import api
from moirl_ros.core import scenes
from moirl_ros.core.errors import InvalidOptionsError
from moirl_ros.core.irl.metrics import evaluate, usable
from moirl_ros.core.irl.moirl import MoIrl
from moirl_ros.learning import LEARNING_THREADS
import numpy as np


@dataclasses.dataclass(frozen=True)
class TestScore:
    """One learned cost rolled out in one test scene."""

    expert: int
    scene: str
    usable: bool
    cost_ratio: float
    goal_distance: float
    collisions: int
    limit_violation: float


def _problem(task):
    """Return the task's feature OCP, on one thread as irl_node's (moirl_ros.learning)."""
    ocp = task.make_ocp()
    ocp.problem.nthreads = LEARNING_THREADS
    return ocp


def _learn_many(tasks, demos, *, method: str, rng: np.random.Generator):
    """MO-IRL over demonstrations of several scenes into one weight vector.

    Returns:
        (weights, wall s, CPU s, iterations).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    learner = MoIrl(tasks[0].feature_names, options=tasks[0].irl_options(method), rng=rng)
    for task, demo in zip(tasks, demos):
        learner.add_demonstration(demo, features=_problem(task))
    while not learner.done:
        learner.step()
    result = learner.result()
    return (result.weights, time.perf_counter() - t0, time.process_time() - c0,
            result.iterations)


def _learn_one(task, demo, *, algorithm: str, method: str, rng: np.random.Generator):
    """One take, one scene, one learner of api.ALGORITHMS; as :func:`_learn_many`."""
    options = api.baseline_options(algorithm, task.name)
    if algorithm == 'mo':
        options = task.irl_options(method)
    t0, c0 = time.perf_counter(), time.process_time()
    result = api.ALGORITHMS[algorithm](demo, features=_problem(task), rng=rng, callback=None,
                                       options=options)
    return (result.weights, time.perf_counter() - t0, time.process_time() - c0,
            result.iterations)


def _score(task, weights, *, expert: int) -> TestScore:
    ev = evaluate(task, weights, rng=np.random.default_rng(0), n_rollouts=0,
                  demo=task.demonstration())
    return TestScore(expert=expert, scene=task.name, usable=usable(ev.rollout, ev.cost_ratio),
                     cost_ratio=ev.cost_ratio, goal_distance=ev.goal_distance,
                     collisions=ev.collisions, limit_violation=ev.limit_violation)


def generalize(task: str, *, n_train: int, n_test: int, n_demos: int, n_experts: int = 1,
               sigma: float = 0.5, seed: int = 0, method: str = 'default',
               algorithm: str = 'mo', in_scene: bool = False,
               progress: Callable[[str], None] | None = None) -> dict:
    """Learn in train scenes, score on held-out test scenes.

    Args:
        task: 'pm' or 'kuka' (moirl_ros.core.scenes.SCENE_TASKS).
        n_train: train scenes per expert (>= 1; 0 with in_scene).
        n_test: test scenes per expert (>= 1).
        n_demos: takes learned from (>= 1), the train scenes' demonstrations in turn (a
            scene gives one demonstration: n_demos <= n_train); 1 with in_scene.
        n_experts: expert weightings: the nominal one, then n_experts - 1 perturbed ones.
        sigma: log-normal sigma of the perturbations.
        seed: seeds the scenes, the perturbations and the learners.
        method: MO-IRL's preset, 'default' or 'paper'.
        algorithm: 'mo', or with in_scene also 'is' or 'pi2' (single-take learners).
        in_scene: learn each test scene's cost from its own take instead.
        progress: called with one line per learned cost.

    Returns:
        The JSON content: the arguments, per test the score, and a summary (usable count and
        rate, median learn time and per take, scenes redrawn because their expert failed).

    Raises:
        InvalidOptionsError: a count out of range, an unknown task, method or algorithm.
        InvalidSceneError: the generator found no scenes (see random_tasks).
    """
    scenes.check_scene_task(task)
    say = progress or (lambda line: None)
    if method not in api.METHODS:
        raise InvalidOptionsError(f'unknown method {method!r}; known {list(api.METHODS)}')
    if algorithm not in api.ALGORITHMS:
        raise InvalidOptionsError(f'unknown algorithm {algorithm!r}; known '
                                  f'{list(api.ALGORITHMS)}')
    if algorithm != 'mo' and not in_scene:
        raise InvalidOptionsError(f'algorithm {algorithm!r} learns from one take: use in_scene '
                                  '(--in-scene); MO-IRL learns from takes of several scenes')
    if n_test < 1 or n_experts < 1:
        raise InvalidOptionsError(f'test scenes and experts must be >= 1, got {n_test} and '
                                  f'{n_experts}')
    if in_scene:
        if n_demos != 1 or n_train != 0:
            raise InvalidOptionsError('in_scene learns each test scene from its own take: '
                                      f'demos 1 and train 0, got {n_demos} and {n_train}')
    elif not 1 <= n_demos <= n_train:
        raise InvalidOptionsError(f'demos must be in [1, train scenes = {n_train}] (one take '
                                  f'per train scene), got {n_demos}')
    nominal = scenes.nominal_expert(task)
    tests: list[TestScore] = []
    learn_s: list[float] = []
    learn_cpu_s: list[float] = []
    iterations: list[int] = []
    failed = drawn = 0
    for e in range(n_experts):
        rng = np.random.default_rng([seed, e])
        weights = nominal if e == 0 else scenes.perturbed_expert(nominal, rng, sigma=sigma)
        train = (scenes.random_tasks(task, rng, n_train, expert_weights=weights,
                                     name=f'e{e}_train') if n_train else None)
        test = scenes.random_tasks(task, rng, n_test, expert_weights=weights,
                                   name=f'e{e}_test')
        for drawn_set in (train, test):
            if drawn_set is not None:
                failed += drawn_set.expert_failed
                drawn += drawn_set.draws
        learn_rng = np.random.default_rng([seed, e, 1])
        if in_scene:
            for t in test.tasks:
                w, s, cpu, it = _learn_one(t, t.demonstration(), algorithm=algorithm,
                                           method=method, rng=learn_rng)
                learn_s.append(s)
                learn_cpu_s.append(cpu)
                iterations.append(it)
                tests.append(_score(t, w, expert=e))
                say(_line(tests[-1], s))
            continue
        takes = [train.tasks[i % n_train] for i in range(n_demos)]
        w, s, cpu, it = _learn_many(takes, [t.demonstration() for t in takes], method=method,
                                    rng=learn_rng)
        learn_s.append(s)
        learn_cpu_s.append(cpu)
        iterations.append(it)
        for t in test.tasks:
            tests.append(_score(t, w, expert=e))
            say(_line(tests[-1], s))
    n_usable = sum(t.usable for t in tests)
    summary = {
        'tests': len(tests), 'usable': n_usable, 'usable_rate': n_usable / len(tests),
        'median_learn_s': statistics.median(learn_s),
        'median_learn_s_per_take': statistics.median(learn_s) / n_demos,
        'median_learn_cpu_s': statistics.median(learn_cpu_s),
        'median_iterations': statistics.median(iterations),
        'median_cost_ratio': statistics.median(t.cost_ratio for t in tests),
        'scenes_drawn': drawn, 'scenes_redrawn_expert_failed': failed}
    return {'task': task, 'train': n_train, 'test': n_test, 'demos': n_demos,
            'experts': n_experts, 'sigma': sigma, 'seed': seed, 'method': method,
            'algorithm': algorithm, 'in_scene': in_scene, 'summary': summary,
            'scores': [dataclasses.asdict(t) for t in tests]}


def _line(score: TestScore, learn_s: float) -> str:
    return (f'expert {score.expert:2d}  {score.scene:14s} '
            f'{"usable" if score.usable else "NOT usable"}  ratio {score.cost_ratio:8.4f}  '
            f'goal {score.goal_distance:.3f} m  collisions {score.collisions:3d}  '
            f'learned in {learn_s:.2f} s')


def table(data: dict) -> str:
    """Return the summary of :func:`generalize` as a text table."""
    s = data['summary']
    how = ('each test scene from its own take' if data['in_scene'] else
           f"{data['demos']} take(s) in {data['train']} train scene(s)")
    rows = [f"{data['task']}: {data['algorithm']} ({data['method']}), {how}, "
            f"{data['experts']} expert weighting(s), sigma {data['sigma']:g}, seed {data['seed']}",
            f"{'tests':>6} {'usable':>7} {'rate':>6} {'median ratio':>12} "
            f"{'learn s (median)':>16} {'per take':>8} {'CPU s':>6} {'iter':>5} "
            f"{'redrawn':>8}",
            f"{s['tests']:6d} {s['usable']:7d} {100 * s['usable_rate']:5.1f}% "
            f"{s['median_cost_ratio']:12.4f} {s['median_learn_s']:16.3f} "
            f"{s['median_learn_s_per_take']:8.3f} {s['median_learn_cpu_s']:6.3f} "
            f"{s['median_iterations']:5g} "
            f"{s['scenes_redrawn_expert_failed']:4d}/{s['scenes_drawn']}"]
    return '\n'.join(rows)
