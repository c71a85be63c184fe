#!/usr/bin/env python3
"""Benchmark MO-IRL against IS-IRL and PI2-IRL on PM1 and the Kuka task, in ONE run.

Per task and algorithm (each repeat one ``api.learn`` call, learning loop timed only): wall
time min / median over repeats, iterations, OC solves, samples, cost ratio
w*.Phi / w*.Phi* (cold rollout from the demonstration's start), goal distance, collisions.
Then, per task, whether MO-IRL is faster than both baselines (by the minimum and by the
median), whether its cost ratio is no worse than either (issue 4's speed section), which
algorithms learned a cost whose rollout reaches the goal without collision, and each one's
time to a usable cost: the learning time until the first iteration whose weights succeed
(bench_kuka_learn.ok: no collision, goal reached, ratio < 1.1, within the joint limits).

With --experts N (Kuka tasks): success and cost-ratio range of each algorithm over N expert
weightings (the built-in one and perturbed ones, as bench_kuka_learn.py), and for the
baselines also with the other choice of a fixed control weight (api.baseline_options: IS-IRL
fixes none under the Kuka's bound, PI2-IRL fixes it).

Usage: python bench/bench_baselines.py [--repeats 3] [--tasks pm1 kuka] [--seed 0]
       [--experts 6]
"""

from __future__ import annotations

import argparse
import statistics
import sys

import dataclasses

import numpy as np

from moirl_ros import api
from moirl_ros.core.irl.metrics import evaluate
from moirl_ros.core.tasks import get_task
from moirl_ros.reproduce import LABELS, samples_used
from bench_kuka_learn import ok, perturbed_task    # bench/ is the script's directory

ALGORITHMS = ('mo', 'is', 'pi2')


def time_to_usable(rep) -> tuple[float | None, int | None]:
    """Learning time (s) of ``rep`` until the first iteration whose weights pass
    bench_kuka_learn's ok() from a cold rollout (no collision, goal within the tolerance,
    cost ratio < 1.1, within the joint limits), and that iteration; (None, None) if none does.
    The time before the first iteration (initial solve or samples) counts."""
    history = rep.result.history
    elapsed = rep.wall_time_s - sum(r.wall_time_s for r in history)
    for r in history:
        elapsed += r.wall_time_s
        ev = evaluate(rep.task, r.weights, rng=np.random.default_rng(0), n_rollouts=0,
                      demo=rep.demonstration)
        if ok(ev, rep.task.goal_tolerance):
            return elapsed, r.iteration
    return None, None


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
            walls = []
            for _ in range(args.repeats):
                rep = api.learn(task, seed=args.seed, algorithm=algo, n_rollouts=0)
                walls.append(rep.wall_time_s)
            ev = rep.evaluation       # deterministic under the seed: the last repeat's
            usable_s, usable_it = time_to_usable(rep)
            rows[algo] = dict(min=min(walls), median=statistics.median(walls),
                              it=rep.result.iterations, oc=rep.result.oc_solves,
                              samples=samples_used(rep.result), ratio=ev.cost_ratio,
                              goal=ev.goal_distance, coll=ev.collisions,
                              success=ev.rollout.success, usable_s=usable_s,
                              usable_it=usable_it)
            r = rows[algo]
            print(f'{task:6s} {LABELS[algo]:8s} wall min {r["min"]:7.3f} s  median '
                  f'{r["median"]:7.3f} s  it {r["it"]:3d}  oc {r["oc"]:3d}  samples '
                  f'{r["samples"]:3d}  cost ratio {r["ratio"]:9.4f}  goal {r["goal"]:.3f} m  '
                  f'collisions {r["coll"]}', flush=True)
        mo = rows['mo']
        faster_min = all(mo['min'] < rows[a]['min'] for a in ('is', 'pi2'))
        faster_med = all(mo['median'] < rows[a]['median'] for a in ('is', 'pi2'))
        no_worse = all(mo['ratio'] <= rows[a]['ratio'] for a in ('is', 'pi2'))
        reached = [LABELS[a] for a in ALGORITHMS if rows[a]['success']]
        usable = '; '.join(
            f'{LABELS[a]} ' + ('never' if rows[a]['usable_s'] is None else
                               f'{rows[a]["usable_s"]:.3f} s (iteration {rows[a]["usable_it"]} '
                               f'of {rows[a]["it"]})') for a in ALGORITHMS)
        verdicts.append((task, faster_min, faster_med, no_worse, reached, usable))
    print()
    for task, fmin, fmed, no_worse, reached, usable in verdicts:
        print(f'{task:6s} MO-IRL faster than IS-IRL and PI2-IRL: by min {"YES" if fmin else "NO"}'
              f', by median {"YES" if fmed else "NO"};  cost ratio no worse than either: '
              f'{"YES" if no_worse else "NO"};  learned a cost that reaches the goal without '
              f'collision: {", ".join(reached) or "none"}')
        print(f'{"":6s} time to a usable cost (the first iteration whose weights succeed, ratio '
              f'< 1.1; last repeat): {usable}')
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
                n_ok += ok(ev, task.goal_tolerance)
                ratios.append(ev.cost_ratio)
            print(f'  {name:12} {LABELS[algo]:8} control {label:15} success {n_ok}/'
                  f'{len(experts)}  cost ratio {min(ratios):.3f}-{max(ratios):.3f}  median '
                  f'{statistics.median(ratios):.3f}', flush=True)


if __name__ == '__main__':
    sys.exit(main())
