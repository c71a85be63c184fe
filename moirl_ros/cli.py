"""``moirl`` command line (ros2cli style: one subcommand per verb, thin over moirl_ros.api).

Add a subcommand by writing ``add_<verb>(subparsers)`` that sets ``func`` and appending
it to SUBCOMMANDS.
"""

from __future__ import annotations

import argparse
import json
import sys

from moirl_ros.core.errors import MoirlError


def _fmt_record(r) -> str:
    return (f'iter {r.iteration:3d}  alpha {r.alpha:<7.4g} '
            f'{"accepted" if r.accepted else "rejected"}  trials {r.trials:2d}  '
            f'm1 {r.m1:10.4g}  m2 {r.m2:10.4g}  gap {r.cost_gap:9.3g}  '
            f'samples {r.n_samples:3d}  oc {r.oc_solves:3d}  {r.wall_time_s * 1e3:7.1f} ms')


def _cmd_learn(args) -> int:
    from moirl_ros import api

    def progress(record):
        print(_fmt_record(record), flush=True)

    report = api.learn(args.task, scene=args.scene, seed=args.seed, algorithm=args.algorithm,
                       n_rollouts=args.rollouts, callback=progress)
    data = report.to_json()
    ev = report.evaluation
    print(f'\n{report.result.message}')
    rows = [('task', data['task']), ('algorithm', data['algorithm']),
            ('iterations', data['iterations']), ('OC solves', data['oc_solves']),
            ('wall time [s]', f'{data["wall_time_s"]:.3f}'),
            ('cost ratio w*.Phi_MO / w*.Phi*', f'{data["cost_ratio"]:.4f}'),
            ('feature distance ||Phi*-Phi_MO||/||Phi*||', f'{data["feature_distance"]:.4f}'),
            ('goal distance [m]', f'{data["goal_distance"]:.3f}'),
            ('collisions [knots]', data['collisions'])]
    width = max(len(k) for k, _ in rows)
    print('-' * (width + 14))
    for key, value in rows:
        print(f'{key:<{width}}  {value}')
    print('-' * (width + 14))
    print('learned weights (normalised by their maximum):')
    for name, value in data['normalized_weights'].items():
        print(f'  {name:<24} {value:.4g}')
    n_ok = sum(r.success for r in ev.generalization)
    print(f'generalisation: {n_ok}/{len(ev.generalization)} rollouts from other starts reach '
          f'the goal without collision ({100 * ev.generalization_success_rate:.0f} %)')
    for r in ev.generalization:
        print(f'  start ({r.start[0]:5.2f}, {r.start[1]:5.2f})  goal distance '
              f'{r.goal_distance:6.3f} m  collisions {r.collisions:2d}  '
              f'{"ok" if r.success else "FAIL"}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(data, fh, indent=2)
        print(f'wrote {args.json}')
    if args.png:
        from moirl_ros import plots
        plots.plot_learning(report, args.png)
        print(f'wrote {args.png}')
    return 0


def add_learn(subparsers) -> None:
    p = subparsers.add_parser('learn', help='learn cost weights from a task demonstration',
                              description='Learn the weights of a task from its '
                              'demonstration, then score them (cost ratio, feature distance, '
                              'goal, collisions, generalisation).')
    p.add_argument('task', help='task name, e.g. pm1, pm2, pm3')
    p.add_argument('--scene', metavar='FILE', help='YAML scene replacing the built-in one')
    p.add_argument('--json', metavar='FILE', help='write the figures as JSON')
    p.add_argument('--png', metavar='FILE', help='write a figure like the paper\'s Fig. 1')
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('--algorithm', default='mo', help='learner (default mo: MO-IRL)')
    p.add_argument('--rollouts', type=int, default=8,
                   help='generalisation rollouts from other starts (default 8)')
    p.set_defaults(func=_cmd_learn)


SUBCOMMANDS = [add_learn]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='moirl', description='MO-IRL cost learning')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    subparsers.required = True
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except MoirlError as exc:
        print(f'moirl {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
