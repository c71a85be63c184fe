#!/usr/bin/env python3
"""Benchmark MO-IRL on PM1-PM3: the default method, its ablations and the paper-literal one.

Per task and variant: wall time min/median over repeats (learning loop only), iterations,
OC solves, cost ratio w*.Phi_MO / w*.Phi* (cold rollout from the demonstration's start),
feature distance, goal distance, collisions, generalisation success over 8 other starts.
Then a robustness table over perturbed expert weightings (success = no collision, goal
distance < 0.5 m, cost ratio < 1.1): the ordering of the paper's Fig. 3, per task and pooled
over the tasks, with the verdict whether the full method is best (most successes pooled).

Usage: python bench/bench_pointmass.py [--repeats 5] [--experts 12] [--tasks pm1 pm2 pm3]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

from moirl_ros.core.irl.metrics import evaluate, usable
from moirl_ros.core.irl.moirl import moirl, MoIrlOptions
from moirl_ros.core.tasks.pointmass import builtin_scene, PointMassTask
import numpy as np

ABLATIONS = ('full', 'no_subsampling', 'no_regularization', 'no_step_acceptance', 'none')


def variants(task: PointMassTask) -> dict[str, MoIrlOptions]:
    """Return the task's own options and the paper's, with ablations.

    The task's own options are what ``moirl learn`` runs.
    """
    out = {}
    for base_name in ('default', 'paper'):
        base = task.irl_options(base_name)
        for ab in ABLATIONS:
            out[f'{base_name}/{ab}'] = base.ablation(ab)
    return out


def learn_once(task, demo, options):
    ocp = task.make_ocp()       # fresh, neutral weights: the learner never sees the expert's
    t0 = time.perf_counter()
    res = moirl(demo, features=ocp, options=options, rng=np.random.default_rng(0))
    return res, time.perf_counter() - t0


def perturbed_task(name: str, rng: np.random.Generator) -> PointMassTask:
    """Return the scene with each expert weight scaled by a log-uniform factor in [1/3, 3]."""
    scene = builtin_scene(name)
    ew = {k: v * float(np.exp(rng.uniform(-np.log(3), np.log(3))))
          for k, v in scene.expert_weights.items()}
    return PointMassTask(dataclasses.replace(scene, expert_weights=ew), name=name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--experts', type=int, default=12, help='perturbed expert weightings')
    ap.add_argument('--tasks', nargs='+', default=['pm1', 'pm2', 'pm3'])
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args(argv)
    hdr = (f'{"task":4} {"variant":30} {"wall min":>8} {"median":>7} {"it":>3} {"oc":>4} '
           f'{"ratio":>9} {"featdist":>8} {"goal m":>7} {"coll":>4} {"gen":>5}  stop')
    print(hdr)
    print('-' * len(hdr))
    for name in args.tasks:
        task = PointMassTask(builtin_scene(name), name=name)
        demo = task.demonstration()
        for vname, opts in variants(task).items():
            walls = []
            res = None
            for _ in range(args.repeats):
                res, wall = learn_once(task, demo, opts)
                walls.append(wall)
            ev = evaluate(task, res.weights, rng=np.random.default_rng(args.seed),
                          n_rollouts=8, demo=demo)
            print(f'{name:4} {vname:30} {min(walls):8.3f} {statistics.median(walls):7.3f} '
                  f'{res.iterations:3d} {res.oc_solves:4d} {ev.cost_ratio:9.4f} '
                  f'{ev.feature_distance:8.4f} {ev.goal_distance:7.3f} {ev.collisions:4d} '
                  f'{ev.generalization_success_rate:5.2f}  {res.message[:40]}', flush=True)
        print()
    if args.experts:
        print(f'robustness over {args.experts} perturbed expert weightings per task '
              '(success: no collision, goal < 0.5 m, cost ratio < 1.1; median ratio; '
              'median wall)')
        print(f'{"task":4} {"variant":30} {"success":>8} {"ratio":>9} {"wall":>7}')
        pooled: dict[str, list] = {}
        for name in args.tasks:
            rng = np.random.default_rng(args.seed + 1)
            tasks = [perturbed_task(name, rng) for _ in range(args.experts)]
            demos = [t.demonstration() for t in tasks]
            for vname, opts in variants(tasks[0]).items():
                ok, ratios, walls = 0, [], []
                for t, d in zip(tasks, demos):
                    res, wall = learn_once(t, d, opts)
                    ev = evaluate(t, res.weights, rng=np.random.default_rng(0), n_rollouts=0,
                                  demo=d)
                    ok += usable(ev.rollout, ev.cost_ratio)   # goal_tolerance 0.5 m
                    ratios.append(ev.cost_ratio)
                    walls.append(wall)
                print(f'{name:4} {vname:30} {ok:4d}/{len(tasks):<3d} '
                      f'{statistics.median(ratios):9.4f} {statistics.median(walls):7.3f}',
                      flush=True)
                pooled.setdefault(vname, [0, []])[0] += ok
                pooled[vname][1].extend(ratios)
            print()
        n = args.experts * len(args.tasks)
        for vname, (ok, ratios) in pooled.items():
            print(f'{"all":4} {vname:30} {ok:4d}/{n:<3d} {statistics.median(ratios):9.4f}')
        for base in ('default', 'paper'):
            full = pooled[f'{base}/full'][0]
            others = {v: ok for v, (ok, _) in pooled.items()
                      if v.startswith(base + '/') and not v.endswith('/full')}
            best = all(full > ok for ok in others.values())
            listed = ', '.join(f'{v.split("/")[1]} {ok}' for v, ok in others.items())
            print(f'{base}: the full method is best (pooled successes {full} vs {listed}): '
                  f'{"YES" if best else "NO"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
