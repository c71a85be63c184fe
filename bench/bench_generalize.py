#!/usr/bin/env python3
"""Benchmark held-out generalisation (issue 21's targets), printed beside the targets.

1. Point mass, each random test scene x perturbed expert learned from its own take (MO-IRL,
   and IS-IRL / PI2-IRL on a share of them): usable rate, median learn time.
2. Point mass, one cost from 3 takes in train scenes, scored in unseen test scenes.
3. Kuka, one cost from <= 3 takes in random train scenes, scored in >= 30 unseen scenes.
4. Kuka, perturbed experts on the built-in scene, each learned from its take.
5. Transfer from the built-in Kuka scene: the paper's moved scene, a box added, one removed,
   the goal moved by 10 cm.
6. MO-IRL against IS-IRL and PI2-IRL on the built-in Kuka scene (per-link features): time to
   a usable cost, one run.

Perturbed experts: every weight times exp(N(0, 0.5^2)). Usable: metrics.usable (cold
rollout from the take's start reaches the goal, no collision, within the joint limits, cost
ratio < 1.1 under the scene's expert). No default was tuned on these scenes.

Usage: python bench/bench_generalize.py [--pm-experts 20] [--pm-tests 5] [--kuka-tests 30]
       [--kuka-experts 15] [--baseline-share 4] [--seed 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import sys
import time

from moirl_ros import api
from moirl_ros import generalize
from moirl_ros.core import scenes
from moirl_ros.core.irl.metrics import evaluate, time_to_usable, usable
from moirl_ros.core.tasks import get_task, kuka
import numpy as np


def _say(line: str) -> None:
    print(line, flush=True)


def _summary(label: str, data: dict, target: str) -> dict:
    s = data['summary']
    _say(f'  {label}: usable {s["usable"]}/{s["tests"]} = {100 * s["usable_rate"]:.1f} %  '
         f'median learn {s["median_learn_s"]:.3f} s wall, {s["median_learn_cpu_s"]:.3f} s CPU '
         f'({s["median_learn_s_per_take"]:.3f} s per take), median ratio '
         f'{s["median_cost_ratio"]:.4f}, redrawn {s["scenes_redrawn_expert_failed"]}/'
         f'{s["scenes_drawn"]}   target: {target}')
    return {'label': label, 'target': target, **s}


def kuka_experts_builtin(n: int, seed: int) -> dict:
    """Perturbed experts on the built-in Kuka scene, each learned from its own take."""
    base = kuka.builtin_scene('kuka')
    nominal = dict(base.expert_weights)
    ok, failed, learn_s, cpu_s = 0, 0, [], []
    for e in range(n):
        rng = np.random.default_rng([seed, 100, e])
        w = scenes.perturbed_expert(nominal, rng)
        task = kuka.KukaTask(dataclasses.replace(base, expert_weights=w), name='kuka')
        demo = task.demonstration()
        if not task.success(demo):
            _say(f'  expert {e}: its own demonstration fails (left out, as in the issue)')
            failed += 1
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        res = api.ALGORITHMS['mo'](demo, features=task.make_ocp(), rng=rng, callback=None,
                                   options=task.irl_options())
        learn_s.append(time.perf_counter() - t0)
        cpu_s.append(time.process_time() - c0)
        ev = evaluate(task, res.weights, rng=rng, n_rollouts=0, demo=demo)
        good = usable(ev.rollout, ev.cost_ratio)
        ok += good
        _say(f'  expert {e:2d}: {"usable" if good else "NOT usable"} ratio {ev.cost_ratio:.4f} '
             f'collisions {ev.collisions} goal {ev.goal_distance:.3f} m, '
             f'{res.iterations} iterations, {learn_s[-1]:.2f} s')
    out = {'label': 'kuka built-in, perturbed experts', 'usable': ok, 'tests': n - failed,
           'expert_failed': failed,
           'median_learn_s': statistics.median(learn_s) if learn_s else None,
           'median_learn_cpu_s': statistics.median(cpu_s) if cpu_s else None,
           'target': '>= 14/15'}
    _say(f'  usable {ok}/{n - failed} (experts whose take succeeds), median learn '
         f'{out["median_learn_s"]:.3f} s wall, '
         f'{out["median_learn_cpu_s"]:.3f} s CPU   target: >= 14/15, <= 0.2 s per take')
    return out


def added_box(task) -> dict:
    """Return a 10 cm box on the built-in demonstration's path that the expert goes round.

    The first of a fixed list of wrist points whose scene's expert succeeds.
    """
    import pinocchio as pin
    demo = task.demonstration()
    data = task.model.createData()
    for size, lift in ((0.1, 0.0), (0.06, 0.0), (0.06, 0.05), (0.06, -0.05)):
        for share in (0.5, 0.4, 0.6, 0.3, 0.7):
            for cap in task.feature_capsules[::-1]:
                k = int(round(share * demo.horizon))
                pin.forwardKinematics(task.model, data, demo.xs[k, :task.nq])
                a, b = cap.segment(data.oMi[cap.parent_joint])
                box = {'name': 'added', 'position': (0.5 * (a + b) + [0, 0, lift]).tolist(),
                       'size': [size] * 3}
                scene = dict(kuka.SCENES['kuka'], boxes=kuka.SCENES['kuka']['boxes'] + [box])
                try:
                    other = get_task('kuka', scene=scene)
                except Exception:       # the start or the base collides: the next point
                    continue
                if other.success(other.demonstration()):
                    _say(f'  box added at {np.round(box["position"], 3).tolist()}, {size} m '
                         f'(on {cap.link} at {share:.0%} of the demonstration)')
                    return box
    raise RuntimeError('no added box with a successful expert')


def transfer_builtin(seed: int) -> dict:
    """Weights learned on the built-in scene, rolled out in changed scenes."""
    rep = api.learn('kuka', seed=seed, n_rollouts=0)
    w = rep.result.weights
    base = kuka.SCENES['kuka']
    goal = list(base['goal'])
    goal[2] += 0.10
    changed = {
        'moved (kuka_changed)': kuka.SCENES['kuka_changed'],
        'box added': dict(base, boxes=base['boxes'] + [added_box(rep.task)]),
        'box removed': dict(base, boxes=base['boxes'][1:]),
        'goal +10 cm': dict(base, goal=goal)}
    out = {}
    for label, scene in changed.items():
        task = get_task('kuka', scene=scene)
        ev = evaluate(task, w, rng=np.random.default_rng(seed), n_rollouts=0)
        good = usable(ev.rollout, ev.cost_ratio)
        out[label] = {'cost_ratio': ev.cost_ratio, 'collisions': ev.collisions,
                      'goal_distance': ev.goal_distance, 'usable': good}
        _say(f'  {label:22s} ratio {ev.cost_ratio:.4f} collisions {ev.collisions} goal '
             f'{ev.goal_distance:.3f} m {"usable" if good else "NOT usable"}')
    _say('  target: moved <= 1.05 (paper 2.0, per-pair features before: 1.016); usable in '
         'each')
    return out


def baselines_builtin(seed: int) -> dict:
    """MO-IRL, IS-IRL, PI2-IRL on the built-in Kuka scene: time to a usable cost."""
    out = {}
    for algo in ('mo', 'is', 'pi2'):
        rep = api.learn('kuka', seed=seed, algorithm=algo, n_rollouts=0)
        t_usable, it = time_to_usable(rep.task, rep.result, demo=rep.demonstration,
                                      wall_time_s=rep.wall_time_s)
        ev = rep.evaluation
        out[algo] = {'wall_time_s': rep.wall_time_s, 'usable_time_s': t_usable,
                     'usable_iteration': it, 'cost_ratio': ev.cost_ratio,
                     'collisions': ev.collisions, 'goal_distance': ev.goal_distance}
        _say(f'  {algo:4s} returns after {rep.wall_time_s:.2f} s, usable '
             + ('never' if t_usable is None else f'after {t_usable:.2f} s (iteration {it})')
             + f', ratio {ev.cost_ratio:.4f}, collisions {ev.collisions}, goal '
             f'{ev.goal_distance:.3f} m')
    mo = out['mo']['usable_time_s']
    lead = mo is not None and all(out[a]['usable_time_s'] is None or out[a]['usable_time_s'] > mo
                                  for a in ('is', 'pi2'))
    _say(f'  MO-IRL first to a usable cost: {"YES" if lead else "NO"}   target: MO-IRL lead '
         'kept')
    out['mo_leads'] = lead
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--pm-experts', type=int, default=20)
    ap.add_argument('--pm-tests', type=int, default=5, help='test scenes per pm expert')
    ap.add_argument('--baseline-share', type=int, default=4,
                    help='IS-IRL and PI2-IRL on pm run over pm-experts / this')
    ap.add_argument('--kuka-tests', type=int, default=30)
    ap.add_argument('--kuka-train', type=int, default=3)
    ap.add_argument('--kuka-experts', type=int, default=15)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--parts', nargs='+', default=['1', '2', '3', '4', '5', '6'])
    ap.add_argument('--out', help='write every figure as JSON')
    args = ap.parse_args(argv)
    started = time.time()
    results = {'command': ' '.join(['python', 'bench/bench_generalize.py', *sys.argv[1:]]),
               'date': time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime()),
               'machine': f'{platform.machine()} {platform.processor() or ""} '
                          f'{platform.node()}'.strip()}
    if '1' in args.parts:
        _say('1. point mass, each test scene x perturbed expert from its own take')
        data = generalize.generalize('pm', n_train=0, n_test=args.pm_tests, n_demos=1,
                                     n_experts=args.pm_experts, seed=args.seed, in_scene=True)
        results['pm_in_scene'] = {'mo': _summary('MO-IRL', data, '>= 95 %, <= 0.1 s median')}
        n_base = max(1, args.pm_experts // args.baseline_share)
        for algo in ('is', 'pi2'):
            data = generalize.generalize('pm', n_train=0, n_test=args.pm_tests, n_demos=1,
                                         n_experts=n_base, seed=args.seed, in_scene=True,
                                         algorithm=algo)
            results['pm_in_scene'][algo] = _summary(
                f'{algo.upper()}-IRL (first {n_base} experts)', data, 'below MO-IRL')
    if '2' in args.parts:
        _say('2. point mass, one cost from 3 takes in train scenes, unseen test scenes')
        data = generalize.generalize('pm', n_train=3, n_test=args.pm_tests, n_demos=3,
                                     n_experts=args.pm_experts, seed=args.seed)
        results['pm_transfer'] = _summary('MO-IRL', data, '(no target; transfer)')
    if '3' in args.parts:
        _say(f'3. Kuka, one cost from {args.kuka_train} takes in train scenes, '
             f'{args.kuka_tests} unseen scenes')
        data = generalize.generalize('kuka', n_train=args.kuka_train, n_test=args.kuka_tests,
                                     n_demos=args.kuka_train, seed=args.seed,
                                     progress=lambda line: _say('  ' + line))
        results['kuka_transfer'] = _summary('MO-IRL', data, '>= 90 %, <= 0.2 s per take')
    if '4' in args.parts:
        _say(f'4. Kuka built-in scene, {args.kuka_experts} perturbed experts')
        results['kuka_experts'] = kuka_experts_builtin(args.kuka_experts, args.seed)
    if '5' in args.parts:
        _say('5. transfer from the built-in Kuka scene')
        results['kuka_builtin_transfer'] = transfer_builtin(args.seed)
    if '6' in args.parts:
        _say('6. MO-IRL vs IS-IRL vs PI2-IRL, built-in Kuka scene, per-link features')
        results['kuka_baselines'] = baselines_builtin(args.seed)
    results['bench_wall_s'] = time.time() - started
    if args.out:
        with open(args.out, 'w', encoding='utf-8') as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == '__main__':
    sys.exit(main())
