#!/usr/bin/env python3
"""Benchmark MO-IRL on the Kuka reach tasks: the task's preset against the paper's setting.

Per task ('kuka', 'kuka_changed') and variant ('default' = task.irl_options(), 'paper' =
task.irl_options('paper'): bounds 1 >= w >= 0, L = 1, N = 1, no regularisation): wall time
min / median over repeats (learning loop, from add_demonstration to done), iterations, OC
solves, cost ratio w*.Phi_MO / w*.Phi* (cold rollout from the demonstration's start),
feature distance, goal distance, collisions, median wall time of one iteration, time from
the demonstration's arrival (add_demonstration) to the first accepted step, and the share
of 8 rollouts from other starts that reach the goal (2 cm) without collision.

Then the changed environment with the weights learned on 'kuka' (obstacle pairs of the new
boxes get the largest learned obstacle weight, or the weight of the pair at the same index),
a robustness table over perturbed expert weightings (success: no collision, goal < 2 cm,
cost ratio < 1.1, within the joint limits), the expert's local optima (below), and the
unidentified-feature prior on the point-mass tasks.

Local optima: the demonstration is the expert's SQP solution from standing still, one local
optimum of w*. Per expert weighting: its cost under w* against w* solved again from the
learned rollout (another optimum, if cheaper), and the learned weights' rollout cold (the
cost ratio above) and warm-started from the demonstration (what mpc_node's
guide_with_demonstration does); then all of it again with the cheaper optimum as the
demonstration.

Targets (issues #4, #5): learned in <= 5 s, cost ratio <= 1.10 on 'kuka', goal reached with
no collision; one iteration <= 250 ms; demonstration to first accepted step <= 1 s.

With --joint-limit-scales, the robustness table again for each scale of the joint-limit
penalty ('none': the paper's problem without limits), e.g. the sweep behind
kuka.JOINT_LIMIT_SCALE: --experts 15 --joint-limit-scales none 10 30 100 1000
--local-optima 0 --no-pointmass --repeats 1.

With --preset-ablation, the robustness table of the task preset with one of its choices
changed at a time (the check behind kuka.DEFAULT_IRL_OPTIONS), with the count of the tests
that stopped the runs (IrlResult.stop_test: cost_gap, stall, no_step, cap).

Usage: python bench/bench_kuka_learn.py [--repeats 3] [--experts 5] [--local-optima 3]
       [--no-pointmass] [--joint-limit-scales SCALE ...] [--preset-ablation]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time

from moirl_ros.core.irl.identifiability import transfer_weights
from moirl_ros.core.irl.metrics import evaluate, usable
from moirl_ros.core.irl.moirl import MoIrl
from moirl_ros.core.tasks import get_task
from moirl_ros.core.tasks.kuka import builtin_scene, JOINT_LIMIT_SCALE, KukaTask
import numpy as np

VARIANTS = ('default', 'paper')


def learn_timed(task, demo, options) -> tuple:
    """Run one learning run on a fresh neutral OCP.

    Returns (result, wall s, demo-to-first-accepted s, process CPU s: less sensitive than
    wall time to other processes on the machine).
    """
    ocp = task.make_ocp()
    learner = MoIrl(ocp.feature_names, options=options, rng=np.random.default_rng(0))
    c0 = time.process_time()
    t0 = time.perf_counter()
    learner.add_demonstration(demo, features=ocp)
    first = np.nan
    while not learner.done:
        record = learner.step()
        if record.accepted and np.isnan(first):
            first = time.perf_counter() - t0
    return learner.result(), time.perf_counter() - t0, first, time.process_time() - c0


def perturbed_task(name: str, rng: np.random.Generator, *,
                   joint_limits: float | None = JOINT_LIMIT_SCALE) -> KukaTask:
    """Return the scene with each expert weight scaled by a log-uniform factor in [1/3, 3]."""
    scene = builtin_scene(name)
    ew = {k: v * float(np.exp(rng.uniform(-np.log(3), np.log(3))))
          for k, v in scene.expert_weights.items()}
    return KukaTask(dataclasses.replace(scene, expert_weights=ew), name=name,
                    joint_limits=joint_limits)


def ok(ev) -> bool:
    """Return success (metrics.usable).

    Success: no collision, goal within the task's tolerance, cost ratio < 1.1, within the
    joint limits.
    """
    return usable(ev.rollout, ev.cost_ratio)


def local_optima_row(task, demo) -> tuple[str, object]:
    """One line of the local-optima table, and the cheaper optimum of w* (or None)."""
    ocp = task.make_ocp()
    w_star = task.expert_weights
    res, _, _, _ = learn_timed(task, demo, task.irl_options())
    ev = evaluate(task, res.weights, rng=np.random.default_rng(0), n_rollouts=0, demo=demo)
    other = ocp.solve(w_star, init=ev.rollout.trajectory, tol=task.demo_tol,
                      max_iter=task.demo_max_iter).trajectory
    demo_cost, other_cost = ocp.cost(demo, w_star), ocp.cost(other, w_star)
    line = (f'demo {1e4 * demo_cost:7.2f}  other optimum {other_cost / demo_cost:6.3f} x  '
            f'learned: cold {ev.cost_ratio:6.3f} ({ev.collisions} coll)  from demo '
            f'{ev.guided_cost_ratio:6.3f} ({ev.guided.collisions} coll)')
    cheaper = other if other_cost < demo_cost * (1 - 1e-3) and not task.collisions(other) else None
    return line, cheaper


def robustness_row(tasks, demos, options) -> tuple[int, float, float, list[float], dict]:
    """Run MO-IRL with options on each (task, demonstration).

    Returns successes, median cost ratio, median wall time (s), each cold rollout's
    distance outside the joint limits (rad) and how many runs each test stopped
    (IrlResult.stop_test -> count).
    """
    n_ok, ratios, walls, violations = 0, [], [], []
    stops = {}
    for t, d in zip(tasks, demos):
        res, wall, _, _ = learn_timed(t, d, options)
        stops[res.stop_test] = stops.get(res.stop_test, 0) + 1
        ev = evaluate(t, res.weights, rng=np.random.default_rng(0), n_rollouts=0, demo=d)
        n_ok += ok(ev)
        ratios.append(ev.cost_ratio)
        walls.append(wall)
        violations.append(ev.limit_violation)
    return n_ok, statistics.median(ratios), statistics.median(walls), violations, stops


def preset_ablation_table(names, n_experts: int, seed: int) -> None:
    """Print the task preset against itself with one choice changed (kuka.DEFAULT_IRL_OPTIONS)."""
    print(f'\npreset with one choice changed, over {n_experts} expert weightings')
    for name in names:
        rng = np.random.default_rng(seed + 1)
        tasks = [get_task(name)] + [perturbed_task(name, rng) for _ in range(n_experts - 1)]
        demos = [t.demonstration() for t in tasks]
        preset = tasks[0].irl_options()
        variants = {'preset': preset, 'no prior': preset.replace(unidentified_prior=None),
                    'growth x2': preset.replace(max_growth=2.0),
                    'shrink <= 50 %': preset.replace(shrink_floor=0.5),
                    'no sign-flip damping': preset.replace(sign_flip_damping=False),
                    'two-sided gap stop': preset.replace(cost_gap_one_sided=False),
                    '10 trials': preset.replace(max_trials=10),
                    'no stall test': preset.replace(stall_window=None)}
        for label, options in variants.items():
            n_ok, ratio, wall, _, stops = robustness_row(tasks, demos, options)
            print(f'  {name:12} {label:22} success {n_ok:2d}/{len(tasks)}  median ratio '
                  f'{ratio:7.4f}  median wall {wall:5.2f} s  stops {stops}',
                  flush=True)


def joint_limit_scale(text: str) -> str:
    """Parse --joint-limit-scales (argparse type): 'none' or a positive finite number."""
    if text == 'none':
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or 'none'") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'{text!r} must be > 0 and finite')
    return text


def joint_limit_table(names, n_experts: int, scales, seed: int) -> None:
    """Robustness of MO-IRL's preset per joint-limit penalty scale, the same experts."""
    print(f'\nrobustness per joint-limit penalty scale over {n_experts} expert weightings '
          '(success also needs the rollout within the limits; "outside": rollouts that leave '
          'them, by at most "by")')
    for name in names:
        for text in scales:
            scale = None if text == 'none' else float(text)
            rng = np.random.default_rng(seed + 1)
            tasks = [get_task(name, joint_limits=scale)] + [
                perturbed_task(name, rng, joint_limits=scale) for _ in range(n_experts - 1)]
            demos = [t.demonstration() for t in tasks]
            n_ok, ratio, wall, violations, _ = robustness_row(tasks, demos,
                                                              tasks[0].irl_options())
            outside = sum(v > 0 for v in violations)
            print(f'  {name:12} scale {text:>6}  success {n_ok:2d}/{len(tasks)}  median ratio '
                  f'{ratio:7.4f}  median wall {wall:5.2f} s  outside {outside:2d}/{len(tasks)} '
                  f'by {max(violations):.3f} rad', flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--experts', type=int, default=5,
                    help='expert weightings in the robustness table (the built-in first)')
    ap.add_argument('--tasks', nargs='+', default=['kuka', 'kuka_changed'])
    ap.add_argument('--local-optima', type=int, default=3,
                    help='expert weightings in the local-optima table (0: none)')
    ap.add_argument('--no-pointmass', action='store_true',
                    help='skip the unidentified-prior table on PM1-PM3')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--preset-ablation', action='store_true',
                    help='robustness table of the preset with one of its choices changed at a '
                         'time; needs --experts')
    ap.add_argument('--joint-limit-scales', nargs='+', default=[], metavar='SCALE',
                    type=joint_limit_scale,
                    help="robustness table per joint-limit penalty scale ('none': no "
                         'limits in the problem, as in the paper); needs --experts')
    args = ap.parse_args(argv)
    if (args.preset_ablation or args.joint_limit_scales) and args.experts < 1:
        ap.error('--preset-ablation and --joint-limit-scales need --experts >= 1')
    hdr = (f'{"task":12} {"variant":8} {"wall min":>8} {"median":>7} {"it":>3} {"oc":>4} '
           f'{"ratio":>8} {"featdist":>8} {"goal mm":>7} {"coll":>4} {"it ms":>6} '
           f'{"1st ms":>7} {"cpu s":>6} {"gen":>5}  stop')
    print(hdr)
    print('-' * len(hdr))
    learned = {}
    for name in args.tasks:
        task = get_task(name)
        demo = task.demonstration()
        for variant in VARIANTS:
            opts = task.irl_options(variant)
            walls, firsts, iters, cpus = [], [], [], []
            res = None
            for _ in range(args.repeats):
                res, wall, first, cpu = learn_timed(task, demo, opts)
                walls.append(wall)
                cpus.append(cpu)
                firsts.append(first)
                iters += [r.wall_time_s for r in res.history]
            learned[name, variant] = res.weights
            ev = evaluate(task, res.weights, rng=np.random.default_rng(args.seed),
                          n_rollouts=8, demo=demo)
            print(f'{name:12} {variant:8} {min(walls):8.3f} {statistics.median(walls):7.3f} '
                  f'{res.iterations:3d} {res.oc_solves:4d} {ev.cost_ratio:8.4f} '
                  f'{ev.feature_distance:8.4f} {1e3 * ev.goal_distance:7.1f} '
                  f'{ev.collisions:4d} {1e3 * statistics.median(iters):6.0f} '
                  f'{1e3 * np.nanmedian(firsts):7.0f} {statistics.median(cpus):6.2f} '
                  f'{ev.generalization_success_rate:5.2f}  '
                  f'{res.message[:44]}', flush=True)
    if 'kuka' in args.tasks:
        print('\nweights learned on kuka, used on kuka_changed (new boxes: other pair names)')
        src = get_task('kuka')
        dst = get_task('kuka_changed')
        demo = dst.demonstration()
        for variant in VARIANTS:
            for unmatched in ('family_max', 'index'):
                w = transfer_weights(learned['kuka', variant], src.feature_names,
                                     dst.feature_names, unmatched=unmatched)
                ev = evaluate(dst, w, rng=np.random.default_rng(args.seed), n_rollouts=8,
                              demo=demo)
                print(f'  {variant:8} unmatched pairs: {unmatched:10} ratio '
                      f'{ev.cost_ratio:8.4f}  goal {1e3 * ev.goal_distance:6.1f} mm  '
                      f'collisions {ev.collisions:3d}  gen {ev.generalization_success_rate:.2f}',
                      flush=True)
    if args.experts:
        print(f'\nrobustness over {args.experts} expert weightings per task (built-in + '
              'perturbed x[1/3, 3]; success: no collision, goal < 2 cm, ratio < 1.1, within the '
              'joint limits)')
        for name in args.tasks:
            rng = np.random.default_rng(args.seed + 1)
            tasks = [get_task(name)] + [perturbed_task(name, rng)
                                        for _ in range(args.experts - 1)]
            demos = [t.demonstration() for t in tasks]
            for variant in VARIANTS:
                n_ok, ratio, wall, _, _ = robustness_row(tasks, demos,
                                                         tasks[0].irl_options(variant))
                print(f'  {name:12} {variant:8} success {n_ok}/{len(tasks)}  median ratio '
                      f'{ratio:8.4f}  median wall {wall:6.2f} s', flush=True)
    if args.experts and args.preset_ablation:
        preset_ablation_table(args.tasks, args.experts, args.seed)
    if args.experts and args.joint_limit_scales:
        joint_limit_table(args.tasks, args.experts, args.joint_limit_scales, args.seed)
    if args.local_optima:
        print(f'\nlocal optima of w* over {args.local_optima} expert weightings (cost x 1e4; '
              'ratios to the demonstration under w*; "other optimum": w* solved from the '
              'learned cold rollout)')
        for name in args.tasks:
            rng = np.random.default_rng(args.seed + 1)
            tasks = [get_task(name)] + [perturbed_task(name, rng)
                                        for _ in range(args.local_optima - 1)]
            for k, t in enumerate(tasks):
                line, cheaper = local_optima_row(t, t.demonstration())
                print(f'  {name:12} expert {k}  {line}', flush=True)
                if cheaper is not None:
                    line, _ = local_optima_row(t, cheaper)
                    print(f'  {"":12} as demo   {line}', flush=True)
    if not args.no_pointmass:
        print('\nunidentified-feature prior on the point mass (MoIrlOptions() vs '
              "unidentified_prior='family_max'; gen = share of 8 other starts)")
        for name in ('pm1', 'pm2', 'pm3'):
            task = get_task(name)
            demo = task.demonstration()
            base = task.irl_options()
            for prior in (None, 'family_max'):
                res, wall, _, _ = learn_timed(task, demo,
                                              base.replace(unidentified_prior=prior))
                ev = evaluate(task, res.weights, rng=np.random.default_rng(args.seed),
                              n_rollouts=8, demo=demo)
                print(f'  {name:4} prior {str(prior):10} ratio {ev.cost_ratio:7.4f}  goal '
                      f'{ev.goal_distance:6.3f} m  collisions {ev.collisions:3d}  gen '
                      f'{ev.generalization_success_rate:.2f}  it {res.iterations:2d}  '
                      f'wall {wall:.2f} s', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
