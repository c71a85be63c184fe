"""``moirl`` command line (ros2cli style: one subcommand per verb, thin over moirl_ros.api).

Add a subcommand by writing ``add_<verb>(subparsers)`` that sets ``func`` and appending
it to SUBCOMMANDS.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from moirl_ros.argtypes import nonnegative_float, nonnegative_int, positive_int
from moirl_ros.core.demo import DEFAULT_MIN_KNOTS, MAX_KNOTS
from moirl_ros.core.errors import InvalidOptionsError, MoirlError
from moirl_ros.output import check_output_file, dumps_json, IMAGE_SUFFIXES, write_json, writing


def _fmt_record(r) -> str:
    return (f'iter {r.iteration:3d}  alpha {r.alpha:<7.4g} '
            f'{"accepted" if r.accepted else "rejected"}  trials {r.trials:2d}  '
            f'm1 {r.m1:10.4g}  m2 {r.m2:10.4g}  gap {r.cost_gap:9.3g}  '
            f'samples {r.n_samples:3d}  oc {r.oc_solves:3d}  {r.wall_time_s * 1e3:7.1f} ms')


def _cmd_learn(args) -> int:
    if args.json != '-':
        _learn(args)
        return 0
    # --json -: the JSON alone on stdout (for a pipe into jq), the report on stderr.
    with contextlib.redirect_stdout(sys.stderr):
        data = _learn(args)
    sys.stdout.write(dumps_json(data))
    return 0


def _learn(args) -> dict:
    """Learn, print the report and write --json FILE and --png; returns the JSON data."""
    from moirl_ros import api

    def progress(record):
        print(_fmt_record(record), flush=True)

    def rejected(demo_id, exc):
        print(f'moirl learn: demonstration {demo_id!r} skipped: {exc}', file=sys.stderr,
              flush=True)

    # Checked before learning: a run must not be lost to a path it cannot write at the end.
    if args.json and args.json != '-':
        check_output_file(args.json, what='--json')
    if args.png:
        check_output_file(args.png, what='--png', suffixes=IMAGE_SUFFIXES)
    if args.bag:
        if args.no_joint_limits:
            raise MoirlError('--no-joint-limits: --bag learns with the problem irl_node '
                             'solves, joint limits included; leave it out (moirl learn TASK '
                             '--no-joint-limits)')
        if args.algorithm not in (None, 'mo'):
            raise MoirlError(f'--algorithm {args.algorithm}: --bag learns with MO-IRL, as '
                             'irl_node does; the baselines learn a task (moirl learn TASK)')
        try:
            report = api.learn_bag(args.bag, topic=args.demo_topic,
                                   task_name=args.task or 'kuka', scene=args.scene,
                                   seed=args.seed, n_rollouts=args.rollouts,
                                   min_knots=args.min_knots, max_knots=args.max_knots,
                                   callback=progress, on_rejected=rejected)
        except InvalidOptionsError as exc:
            if exc.option not in ('min_knots', 'max_knots'):
                raise
            raise exc.renamed(f'--{exc.option.replace("_", "-")}', requirement=(
                exc.requirement.replace('min_knots', '--min-knots'))) from exc
    elif args.task is None:
        raise MoirlError('give a task (pm1, pm2, pm3, kuka, kuka_changed) or --bag BAG')
    else:
        if args.method != 'default' and args.algorithm not in (None, 'mo'):
            raise MoirlError(f'--method {args.method}: a preset of MO-IRL; leave out '
                             f'--algorithm {args.algorithm}')
        report = api.learn(args.task, scene=args.scene, seed=args.seed,
                           algorithm=args.algorithm or 'mo', n_rollouts=args.rollouts,
                           callback=progress, joint_limits=not args.no_joint_limits,
                           method=args.method)
    data = report.to_json()
    ev = report.evaluation
    print(f'\n{report.result.message}')

    # Only the hidden expert weights score a cost: a bag's scene, or a --scene without them,
    # has none.
    def scored(ratio: float) -> str:
        if report.task.expert_weights is None:
            return 'n/a (the scene has no expert_weights)'
        return f'{ratio:.4f}'
    ratio = scored(data['cost_ratio'])
    guided = f'{scored(data["guided_cost_ratio"])} ({data["guided_collisions"]} colliding knots)'
    rows = [('task', data['task']), ('algorithm', data['algorithm']),
            ('iterations', data['iterations']), ('OC solves', data['oc_solves']),
            ('wall time [s]', f'{data["wall_time_s"]:.3f}'),
            ('cost ratio w*.Phi / w*.Phi* (learned / demo)', ratio),
            ('feature distance ||Phi* - Phi||/||Phi*||', f'{data["feature_distance"]:.4f}'),
            ('goal distance [m]', f'{data["goal_distance"]:.3f}'),
            ('goal distance of the demonstration [m]',
             f'{data["demonstration_goal_distance"]:.3f}'),
            ('collisions [knots]', data['collisions']),
            *([] if data['joint_limit_violation'] is None else [
                ('outside the joint limits by [rad]', f'{data["joint_limit_violation"]:.3f}')]),
            ('cost ratio, warm-started from the demo', guided)]
    width = max(len(k) for k, _ in rows)
    print('-' * (width + 14))
    for key, value in rows:
        print(f'{key:<{width}}  {value}')
    print('-' * (width + 14))
    tolerance = report.task.goal_tolerance
    if data['demonstration_goal_distance'] >= tolerance:
        # Then no learner can reach it either: say so before anyone reads the weights.
        duration = getattr(report.task, 'duration_s', None)
        print(f'note: the demonstration itself ends {data["demonstration_goal_distance"]:.3f} m '
              f'from the goal (tolerance {tolerance:g} m)'
              + (f"; is the goal reachable in the task's {duration:.3g} s?"
                 if duration is not None else ''))
    learned = data['normalized_weights']
    expert = report.task.expert_weights
    width = max(len(n) for n in learned)
    if expert is None or not expert.max() > 0:
        print('learned weights (normalised by their maximum):')
        for name, value in learned.items():
            print(f'  {name:<{width}}  {value:.4g}')
    else:
        # The experimenter's view: the hidden weights, shown only now, never to the learner.
        print('weights normalised by their maximum:')
        print(f'  {"feature":<{width}}  {"learned":>10}  {"expert":>10}')
        for (name, value), w_star in zip(learned.items(), expert / expert.max()):
            print(f'  {name:<{width}}  {value:10.4g}  {w_star:10.4g}')
    n_ok = sum(r.success for r in ev.generalization)
    limits = data['joint_limit_violation'] is not None
    if ev.generalization:
        print(f'generalisation: {n_ok}/{len(ev.generalization)} rollouts from other starts reach '
              'the goal without collision' + (', within the joint limits' if limits else '')
              + f' ({100 * ev.generalization_success_rate:.0f} %)')
    # A start's configuration: the point mass's (x, y), the arm's joint angles.
    n_start = getattr(report.task, 'nq', 2)
    for r in ev.generalization:
        start = ', '.join(f'{v:5.2f}' for v in r.start[:n_start])
        outside = f'  outside the limits {r.limit_violation:5.3f} rad' if limits else ''
        print(f'  start ({start})  goal distance '
              f'{r.goal_distance:6.3f} m  collisions {r.collisions:2d}{outside}  '
              f'{"ok" if r.success else "FAIL"}')
    if args.json and args.json != '-':
        with writing(args.json, what='--json'):
            write_json(args.json, data)
        print(f'wrote {args.json}')
    if args.png:
        from moirl_ros import plots
        with writing(args.png, what='--png'):
            plots.plot_learning(report, args.png)
        print(f'wrote {args.png}')
    return data


def add_learn(subparsers) -> None:
    p = subparsers.add_parser('learn', help='learn cost weights from a task demonstration',
                              description='Learn the weights of a task from its '
                              'demonstration, then score them (cost ratio, feature distance, '
                              'goal, collisions, generalisation).')
    p.add_argument('task', nargs='?',
                   help='task name: pm1, pm2, pm3, kuka, kuka_changed (with --bag: whose '
                   'features apply, default kuka)')
    p.add_argument('--scene', metavar='FILE', help='YAML scene replacing the built-in one '
                   '(with --bag: the scene with its expert weights, to score against)')
    p.add_argument('--bag', metavar='BAG', help='learn from the demonstrations in a rosbag2 '
                   '(offline, the same code path as irl_node)')
    p.add_argument('--demo-topic', default='/moirl/demonstration',
                   help='Demonstration topic in the bag (default /moirl/demonstration)')
    p.add_argument('--min-knots', type=nonnegative_int, default=DEFAULT_MIN_KNOTS,
                   help="with --bag: skip a demonstration with fewer knots, as irl_node's "
                   f'min_knots (default {DEFAULT_MIN_KNOTS})')
    p.add_argument('--max-knots', type=nonnegative_int, default=MAX_KNOTS,
                   help="with --bag: skip a demonstration with more knots, as irl_node's "
                   f'max_knots (default {MAX_KNOTS})')
    p.add_argument('--json', metavar='FILE', help='write the figures as JSON (- for stdout; '
                   'the report then goes to stderr)')
    p.add_argument('--png', metavar='FILE', help="write a figure like the paper's Fig. 1")
    p.add_argument('--seed', type=nonnegative_int, default=0, help='random seed (default 0)')
    p.add_argument('--algorithm',
                   help='learner: mo (MO-IRL, default), is (IS-IRL) or pi2 (PI2-IRL)')
    p.add_argument('--rollouts', type=nonnegative_int, default=8,
                   help='generalisation rollouts from other starts (default 8)')
    p.add_argument('--no-joint-limits', action='store_true',
                   help='Kuka tasks: solve without the joint-limit penalty, as the paper '
                   'does (the demonstration too)')
    p.add_argument('--method', choices=('default', 'paper'), default='default',
                   help="MO-IRL's preset: the task's measured best (default) or the paper's "
                   'Algorithm 1 with its setting for the task')
    p.set_defaults(func=_cmd_learn)


def _cmd_reproduce(args) -> int:
    from moirl_ros import reproduce

    reproduce.reproduce(args.out, tasks=args.tasks or reproduce.TASKS,
                        algorithms=args.algorithms or reproduce.ALGORITHMS, seed=args.seed,
                        n_rollouts=args.rollouts, render=not args.no_render,
                        progress=lambda line: print(line, flush=True),
                        joint_limits=not args.no_joint_limits, method=args.method,
                        fig3_experts=args.fig3_experts)
    print(f'wrote {args.out}/report.md and {args.out}/report.json')
    return 0


def add_reproduce(subparsers) -> None:
    p = subparsers.add_parser('reproduce', help="re-run the paper's comparison (MO, IS, PI2)",
                              description='Learn every task with MO-IRL, IS-IRL and PI2-IRL '
                              "and write report.md (the paper's tables next to ours), "
                              'report.json and PNGs (Fig. 2-like curves, Kuka renders).')
    p.add_argument('--out', default='reproduce', metavar='DIR',
                   help='output directory (default ./reproduce)')
    p.add_argument('--tasks', nargs='+', metavar='TASK',
                   help='tasks (default: pm1 pm2 pm3 kuka kuka_changed)')
    p.add_argument('--algorithms', nargs='+', metavar='ALG',
                   help='algorithms (default: mo is pi2)')
    p.add_argument('--seed', type=nonnegative_int, default=0, help='random seed (default 0)')
    p.add_argument('--rollouts', type=nonnegative_int, default=8,
                   help='generalisation rollouts per run (default 8)')
    p.add_argument('--no-render', action='store_true', help='skip the MuJoCo renders')
    p.add_argument('--no-joint-limits', action='store_true',
                   help="the Kuka tasks without their joint limits, as the paper's")
    p.add_argument('--method', choices=('default', 'paper'), default='default',
                   help="MO-IRL's preset: the task's measured best (default) or the paper's "
                   'Algorithm 1 with its setting for each task')
    p.add_argument('--fig3-experts', type=nonnegative_int, default=5,
                   help="expert weightings of the paper's Fig. 3 ablation panels (a)-(e) on "
                   'PM2, run when the tasks include pm2 (default 5; 0 leaves them out)')
    p.set_defaults(func=_cmd_reproduce)


def _cmd_generalize(args) -> int:
    from moirl_ros import generalize

    if args.out:
        check_output_file(args.out, what='--out')
    data = generalize.generalize(
        args.task, n_train=args.train, n_test=args.test, n_demos=args.demos,
        n_experts=args.experts, sigma=args.sigma, seed=args.seed, method=args.method,
        algorithm=args.algorithm, in_scene=args.in_scene,
        progress=lambda line: print(line, flush=True))
    print()
    print(generalize.table(data))
    if args.out:
        write_json(args.out, data)
        print(f'wrote {args.out}')
    return 0


def add_generalize(subparsers) -> None:
    p = subparsers.add_parser(
        'generalize', help='learn in random train scenes, score on held-out test scenes',
        description='Draw seeded random scenes (point mass: discs between start and goal; '
        "Kuka: boxes over the expert's path), learn one cost from DEMOS expert takes in "
        'TRAIN scenes and report how often it is usable (cold rollout reaches the goal '
        'without collision, within the joint limits, cost ratio < 1.1) in TEST scenes it '
        'never saw; scenes whose expert fails are redrawn and counted.')
    p.add_argument('--task', required=True, choices=('pm', 'kuka'), help='scene family')
    p.add_argument('--train', type=nonnegative_int, default=3,
                   help='train scenes per expert weighting (default 3; 0 with --in-scene)')
    p.add_argument('--test', type=positive_int, default=10,
                   help='held-out test scenes per expert weighting (default 10)')
    p.add_argument('--demos', type=positive_int, default=3,
                   help='takes learned from, one per train scene (default 3)')
    p.add_argument('--experts', type=positive_int, default=1,
                   help='expert weightings: the nominal one, then log-normal perturbations '
                   '(default 1)')
    p.add_argument('--sigma', type=nonnegative_float, default=0.5,
                   help='log-normal sigma of the perturbed experts (default 0.5)')
    p.add_argument('--seed', type=nonnegative_int, default=0, help='random seed (default 0)')
    p.add_argument('--method', choices=('default', 'paper'), default='default',
                   help="MO-IRL's preset (default: the task's measured best)")
    p.add_argument('--algorithm', choices=('mo', 'is', 'pi2'), default='mo',
                   help='learner (default mo; is and pi2 need --in-scene)')
    p.add_argument('--in-scene', action='store_true',
                   help="learn each test scene's cost from its own take (--train 0 --demos 1)")
    p.add_argument('--out', metavar='FILE', help='write the scores and summary as JSON')
    p.set_defaults(func=_cmd_generalize)


def _cmd_demo(args) -> int:
    from moirl_ros import teaching_demo

    return teaching_demo.main(args.args)


def add_demo(subparsers) -> None:
    p = subparsers.add_parser('demo', help='run the teaching loop (what make demo runs)',
                              add_help=False)  # its own parser: moirl demo --help
    p.add_argument('args', nargs=argparse.REMAINDER)
    p.set_defaults(func=_cmd_demo)


def _cmd_teach(args) -> int:
    from moirl_ros.teach import run

    return run.main(args.args)


def add_teach(subparsers) -> None:
    p = subparsers.add_parser('teach', help='teach the robot in the browser (what make teach '
                              'runs)', add_help=False)  # its own parser: moirl teach --help
    p.add_argument('args', nargs=argparse.REMAINDER)
    p.set_defaults(func=_cmd_teach)


def _cmd_take_info(args) -> int:
    from moirl_ros import take_info

    options = {name: getattr(args, name) for name in TAKE_INFO_OPTIONS}
    try:
        info = take_info.take_info(args.bag, topic=args.topic, robot=args.robot,
                                   scene=args.scene, params=args.params, **options)
    except InvalidOptionsError as exc:
        # A value given on the command line is named as its option.
        flag = TAKE_INFO_FLAGS.get(exc.option or '')
        if flag is None or getattr(args, flag[0]) is None:
            raise
        raise exc.renamed(flag[1]) from exc
    sys.stdout.write(dumps_json(info.to_json()) if args.json else info.format() + '\n')
    return 0


#: moirl take-info options that set a demo_recorder parameter of the same name.
TAKE_INFO_OPTIONS = ('dt', 'velocity_threshold', 'still_time', 'speed_window', 'min_samples',
                     'max_gap', 'max_duration', 'effort_source', 'use_receive_time',
                     'reorder_window', 'estimator')
#: Parameter -> (argparse dest, flag) of moirl take-info.
TAKE_INFO_FLAGS = {'joint_states_topic': ('topic', '--topic'),
                   'robot_name': ('robot', '--robot'),
                   **{name: (name, '--' + name.replace('_', '-')) for name in TAKE_INFO_OPTIONS}}


def add_take_info(subparsers) -> None:
    from moirl_ros.argtypes import nonnegative_float, positive_float, positive_int

    p = subparsers.add_parser(
        'take-info', help="what demo_recorder's auto mode makes of a bag's JointState stream",
        description="Run demo_recorder's auto mode, without ROS, on the sensor_msgs/JointState "
        'messages of a rosbag2 bag (moirl record, demo_recorder bag_path, ros2 bag record) '
        'and print the stream (rate, stamp jitter, drops, repeats, out-of-order stamps, '
        'gaps, position noise, noise floor, threshold), the messages the recorder rejects '
        'and why, each motion it cuts with the features of its demonstration (the kuka '
        "task, in the bag's /moirl/scene, else --scene, else the built-in scene) or the "
        'reason it is rejected, why nothing is cut when nothing is, and which of the '
        "bag's demonstrations match a cut take. Each recorder option defaults to --params "
        "FILE's value, else to demo_recorder's default.")
    p.add_argument('bag', help='bag directory (or a .mcap / .db3 file)')
    p.add_argument('--topic', help='JointState topic (parameter joint_states_topic; default '
                   '/joint_states)')
    p.add_argument('--robot', help='robot while the bag has no scene naming one (parameter '
                   'robot_name; default iiwa14)')
    p.add_argument('--scene', metavar='FILE', help='scene YAML of takes before any '
                   '/moirl/scene of the bag (default: the built-in kuka scene)')
    p.add_argument('--params', metavar='FILE', help='demo_recorder params YAML (e.g. '
                   'config/demo_recorder.yaml) whose values replace the defaults')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    for name, kind in (('dt', positive_float), ('velocity_threshold', positive_float),
                       ('still_time', positive_float), ('speed_window', positive_float),
                       ('min_samples', positive_int), ('max_gap', positive_float),
                       ('max_duration', positive_float),
                       ('reorder_window', nonnegative_float)):
        p.add_argument('--' + name.replace('_', '-'), type=kind, metavar='X',
                       help=f"demo_recorder's {name}")
    p.add_argument('--effort-source', metavar='SOURCE',
                   help="demo_recorder's effort_source (auto, measured, rnea)")
    p.add_argument('--estimator', metavar='NAME',
                   help="demo_recorder's estimator (smoothing, interpolate)")
    p.add_argument('--use-receive-time', action='store_true', default=None,
                   help="demo_recorder's use_receive_time: stamp samples with the bag's "
                   'receive time')
    p.set_defaults(func=_cmd_take_info)


def add_bag_commands(subparsers) -> None:
    from moirl_ros.bag_commands import register_commands  # rclpy only for these verbs
    register_commands(subparsers)


SUBCOMMANDS = [add_learn, add_reproduce, add_generalize, add_demo, add_teach,
               add_bag_commands, add_take_info]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='moirl', description='MO-IRL cost learning')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    subparsers.required = True
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] in (['demo'], ['teach']):
        # argparse's REMAINDER drops options that come first (moirl demo --no-bag): these
        # parse their own arguments.
        run = _cmd_demo if argv[0] == 'demo' else _cmd_teach
        return run(argparse.Namespace(args=argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except MoirlError as exc:
        print(f'moirl {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'moirl {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
