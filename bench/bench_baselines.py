#!/usr/bin/env python3
"""Benchmark MO-IRL against IS-IRL and PI2-IRL on PM1 and the Kuka task, in ONE run.

Per task and algorithm (each repeat one ``api.learn`` call, learning loop timed only): wall
time min / median over repeats, iterations, OC solves, samples, cost ratio
w*.Phi / w*.Phi* (cold rollout from the demonstration's start), goal distance, collisions.
Then, per task (issue 4's speed section), whether MO-IRL is faster than both baselines to
a usable cost, whether it returns sooner than both whatever its cost (by the minimum and by
the median), whether its cost ratio is no worse than either, and which algorithms learned a
cost whose rollout reaches the goal without collision. Time to a usable cost
(metrics.time_to_usable): the learning time until the end of the first iteration from which
the weights stay usable, the returned ones included (cold rollout: no collision, goal
reached, ratio < 1.1, within the joint limits), min / median over the repeats; a learner
that never gets there is slower than one that does. Issue 4's "faster" is read as this: a
learner that returns sooner with a cost that fails the task has not learned faster (PI2-IRL
on the Kuka: one fit, about half MO-IRL's time, 35 colliding knots).

With --experts N (Kuka tasks): success and cost-ratio range of each algorithm over N expert
weightings (the built-in one and perturbed ones, as bench_kuka_learn.py), and for the
baselines also with the other choice of a fixed control weight (api.baseline_options: IS-IRL
fixes none under the Kuka's bound, PI2-IRL fixes it).

Usage: python bench/bench_baselines.py [--repeats 3] [--tasks pm1 kuka] [--seed 0]
       [--experts 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys

from bench_kuka_learn import ok, perturbed_task    # bench/ is the script's directory
from moirl_ros import api
from moirl_ros.core.irl.metrics import evaluate, time_to_usable
from moirl_ros.core.tasks import get_task
from moirl_ros.reproduce import LABELS, samples_used
import numpy as np

ALGORITHMS = ('mo', 'is', 'pi2')


def sooner(mo, other, key: str) -> bool:
    """Whether MO-IRL's time ``key`` beats the other learner's; None is never."""
    if mo[key] is None:
        return False
    return other[key] is None or mo[key] < other[key]


def print_verdict(task: str, rows: dict) -> None:
    """Issue 4's speed section for one task, from the rows of main()."""
    mo, baselines = rows['mo'], ('is', 'pi2')

    def yes(flag: bool) -> str:
        return 'YES' if flag else 'NO'

    usable = {k: all(sooner(mo, rows[a], f'usable_{k}') for a in baselines)
              for k in ('min', 'median')}
    returns = {k: all(mo[k] < rows[a][k] for a in baselines) for k in ('min', 'median')}
    no_worse = all(mo['ratio'] <= rows[a]['ratio'] for a in baselines)
    reached = [LABELS[a] for a in ALGORITHMS if rows[a]['success']]
    times = '; '.join(
        f'{LABELS[a]} ' + ('never' if rows[a]['usable_min'] is None else
                           f'{rows[a]["usable_min"]:.3f} / {rows[a]["usable_median"]:.3f} s '
                           f'(iteration {rows[a]["usable_it"]} of {rows[a]["it"]})')
        for a in ALGORITHMS)
    print(f'{task:6s} MO-IRL faster than IS-IRL and PI2-IRL to a usable cost: by min '
          f'{yes(usable["min"])}, by median {yes(usable["median"])};  cost ratio no worse '
          f'than either: {yes(no_worse)}')
    print(f'{"":6s} time to a usable cost (to the first iteration from which the weights '
          f'stay usable, ratio < 1.1; min / median): {times}')
    print(f'{"":6s} returns sooner than both, whatever its cost: by min {yes(returns["min"])}, '
          f'by median {yes(returns["median"])};  learned a cost that reaches the goal without '
          f'collision: {", ".join(reached) or "none"}')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--tasks', nargs='+', default=['pm1', 'kuka'])
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--experts', type=int, default=0,
                    help='expert weightings per Kuka task in the robustness table (0: none)')
    args = ap.parse_args(argv)
    verdicts = []
    for task in args.tasks:
        rows = {}
        for algo in ALGORITHMS:
            walls, usable = [], []
            for _ in range(args.repeats):
                rep = api.learn(task, seed=args.seed, algorithm=algo, n_rollouts=0)
                walls.append(rep.wall_time_s)
                # The iteration is the same in every repeat (seeded); its time is not.
                usable_s, usable_it = time_to_usable(
                    rep.task, rep.result, demo=rep.demonstration, wall_time_s=rep.wall_time_s)
                usable.append(usable_s)
            ev = rep.evaluation       # deterministic under the seed: the last repeat's
            rows[algo] = {'min': min(walls), 'median': statistics.median(walls),
                          'it': rep.result.iterations, 'oc': rep.result.oc_solves,
                          'samples': samples_used(rep.result), 'ratio': ev.cost_ratio,
                          'goal': ev.goal_distance, 'coll': ev.collisions,
                          'success': ev.rollout.success, 'usable_it': usable_it,
                          # A repeat that never got there (none so far: seeded) is never.
                          'usable_min': None if None in usable else min(usable),
                          'usable_median': (None if None in usable
                                            else statistics.median(usable))}
            r = rows[algo]
            print(f'{task:6s} {LABELS[algo]:8s} wall min {r["min"]:7.3f} s  median '
                  f'{r["median"]:7.3f} s  it {r["it"]:3d}  oc {r["oc"]:3d}  samples '
                  f'{r["samples"]:3d}  cost ratio {r["ratio"]:9.4f}  goal {r["goal"]:.3f} m  '
                  f'collisions {r["coll"]}', flush=True)
        verdicts.append((task, rows))
    print()
    for task, rows in verdicts:
        print_verdict(task, rows)
    kuka_tasks = [t for t in args.tasks if t.startswith('kuka')]
    if args.experts and kuka_tasks:
        robustness(kuka_tasks, args.experts, args.seed)
    return 0


def robustness(tasks, n_experts: int, seed: int) -> None:
    """Success (no collision, goal within tolerance, ratio < 1.1) over expert weightings."""
    print(f'\nrobustness over {n_experts} expert weightings per task (built-in + perturbed '
          'x[1/3, 3]); control weight fixed at w0 or free')
    for name in tasks:
        rng = np.random.default_rng(seed + 1)
        experts = [get_task(name)] + [perturbed_task(name, rng)
                                      for _ in range(n_experts - 1)]
        demos = [t.demonstration() for t in experts]
        variants = [('mo', 'preset', None)]
        for algo in ('is', 'pi2'):
            default = api.baseline_options(algo, name)
            other = () if default.fixed else ('running/ureg',)
            variants += [(algo, f'{"fixed" if default.fixed else "free"} (default)', default),
                         (algo, 'fixed' if other else 'free',
                          dataclasses.replace(default, fixed=other))]
        for algo, label, options in variants:
            n_ok, ratios = 0, []
            for task, demo in zip(experts, demos):
                result = api.ALGORITHMS[algo](demo, features=task.make_ocp(),
                                              rng=np.random.default_rng(seed), callback=None,
                                              options=options or task.irl_options())
                ev = evaluate(task, result.weights, rng=np.random.default_rng(seed),
                              n_rollouts=0, demo=demo)
                n_ok += ok(ev)
                ratios.append(ev.cost_ratio)
            print(f'  {name:12} {LABELS[algo]:8} control {label:15} success {n_ok}/'
                  f'{len(experts)}  cost ratio {min(ratios):.3f}-{max(ratios):.3f}  median '
                  f'{statistics.median(ratios):.3f}', flush=True)


if __name__ == '__main__':
    sys.exit(main())
