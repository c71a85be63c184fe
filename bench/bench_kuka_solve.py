#!/usr/bin/env python3
"""Benchmark one OC solve of the Kuka reach task: cold, and warm after a weight change.

Per task and capsule-box residual backend (compiled C++ vs pure Python): SQP wall time
min / median over repeats, iterations, and the solution's goal distance and collisions.

  cold: from x0 held still with zero torques, expert weights, tol 1e-4 x max(w) (the
        learner's setting, FeatureOCP.oc).
  warm: from the previous solution after scaling every weight by a random factor in
        [0.5, 2] (what one MO-IRL step does), same tolerance.

Targets (issue #4): cold <= 0.3 s, warm <= 0.1 s.

Usage: python bench/bench_kuka_solve.py [--repeats 7] [--python-repeats 3]
       [--tasks kuka kuka_changed] [--backends native python]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from moirl_ros.core import residuals
from moirl_ros.core.tasks import get_task
import numpy as np

TOL = 1e-4
MAX_ITER = 100


def bench(task_name: str, backend: str, repeats: int, seed: int = 0) -> dict:
    task = get_task(task_name, residual=backend)
    ocp = task.make_ocp()
    w_star = task.expert_weights
    rng = np.random.default_rng(seed)
    cold, warm, it_cold, it_warm = [], [], [], []
    goal, coll = [], []
    for _ in range(repeats):
        ocp.reset_warm_start()
        t0 = time.perf_counter()
        sol = ocp.solve(w_star, tol=TOL * w_star.max(), max_iter=MAX_ITER)
        cold.append(time.perf_counter() - t0)
        it_cold.append(sol.iterations)
        goal.append(task.goal_distance(sol.trajectory))
        coll.append(task.collisions(sol.trajectory))
        w = w_star * np.exp(rng.uniform(np.log(0.5), np.log(2.0), w_star.size))
        t0 = time.perf_counter()
        sol_w = ocp.solve(w, tol=TOL * w.max(), max_iter=MAX_ITER)  # warm: last solution
        warm.append(time.perf_counter() - t0)
        it_warm.append(sol_w.iterations)
    return {'cold': cold, 'warm': warm, 'it_cold': it_cold, 'it_warm': it_warm, 'goal': goal,
            'coll': coll}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--python-repeats', type=int, default=3)
    parser.add_argument('--tasks', nargs='+', default=['kuka', 'kuka_changed'])
    parser.add_argument('--backends', nargs='+', default=['native', 'python'],
                        choices=['native', 'python'])
    args = parser.parse_args(argv)
    if 'native' in args.backends and not residuals.native_available():
        print('compiled residual not built (python setup.py build_ext --inplace): '
              'benchmarking the Python one only', file=sys.stderr)
        args.backends = [b for b in args.backends if b != 'native']
    print(f'Kuka OC solve, T=100, dt=0.01, 37 features, SQP tol {TOL} x max(w), '
          f'max_iter {MAX_ITER}')
    print(f'{"task":<13} {"residual":<8} {"n":>2} | {"cold min":>8} {"median":>8} {"iter":>5}'
          f' | {"warm min":>8} {"median":>8} {"iter":>5} | {"goal mm":>7} {"coll":>4}')
    ok = True
    for task_name in args.tasks:
        for backend in args.backends:
            n = args.repeats if backend == 'native' else args.python_repeats
            r = bench(task_name, backend, n)
            cold_min, warm_min = min(r['cold']), min(r['warm'])
            print(f'{task_name:<13} {backend:<8} {n:>2} | {cold_min:8.3f} '
                  f'{statistics.median(r["cold"]):8.3f} {statistics.median(r["it_cold"]):5.0f}'
                  f' | {warm_min:8.3f} {statistics.median(r["warm"]):8.3f} '
                  f'{statistics.median(r["it_warm"]):5.0f} | '
                  f'{1e3 * statistics.median(r["goal"]):7.1f} {max(r["coll"]):4d}')
            if backend == 'native':
                ok &= cold_min <= 0.3 and warm_min <= 0.1
    print('targets (compiled, min): cold <= 0.3 s, warm <= 0.1 s:',
          'met' if ok else 'NOT met')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
