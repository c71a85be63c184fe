#!/usr/bin/env python3
"""Benchmark MO-IRL against IS-IRL and PI2-IRL on PM1 and the Kuka task, in ONE run.

Per task and algorithm (each repeat one ``api.learn`` call, learning loop timed only): wall
time min / median over repeats, iterations, OC solves, samples, cost ratio
w*.Phi / w*.Phi* (cold rollout from the demonstration's start), goal distance, collisions.
Then, per task, whether MO-IRL is faster than both baselines (by the minimum and by the
median), whether its cost ratio is no worse than either (issue 4's speed section), and which
algorithms learned a cost whose rollout reaches the goal without collision.

Usage: python bench/bench_baselines.py [--repeats 3] [--tasks pm1 kuka] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import sys

from moirl_ros import api
from moirl_ros.reproduce import LABELS, samples_used

ALGORITHMS = ('mo', 'is', 'pi2')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--tasks', nargs='+', default=['pm1', 'kuka'])
    ap.add_argument('--seed', type=int, default=0)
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
            rows[algo] = dict(min=min(walls), median=statistics.median(walls),
                              it=rep.result.iterations, oc=rep.result.oc_solves,
                              samples=samples_used(rep.result), ratio=ev.cost_ratio,
                              goal=ev.goal_distance, coll=ev.collisions,
                              success=ev.rollout.success)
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
        verdicts.append((task, faster_min, faster_med, no_worse, reached))
    print()
    for task, fmin, fmed, ok, reached in verdicts:
        print(f'{task:6s} MO-IRL faster than IS-IRL and PI2-IRL: by min {"YES" if fmin else "NO"}'
              f', by median {"YES" if fmed else "NO"};  cost ratio no worse than either: '
              f'{"YES" if ok else "NO"};  learned a cost that reaches the goal without '
              f'collision: {", ".join(reached) or "none"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
