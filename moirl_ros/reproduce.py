"""``moirl reproduce``: the paper's comparison of MO-IRL, IS-IRL and PI2-IRL, re-run here.

Per task (PM1-PM3, Kuka same task and changed environment) and algorithm, one
:func:`moirl_ros.api.learn` call (the same one ``moirl learn TASK --algorithm A`` makes);
then the iteration curves of the paper's Fig. 2 from each iteration's OC trajectory, a
MuJoCo render of the Kuka rollouts, and report.md / report.json side by side with the
paper's Tables I-III.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Callable, Sequence

from moirl_ros import api
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidOptionsError, RenderError
from moirl_ros.core.irl.metrics import evaluate, feature_distance, time_to_usable, usable
from moirl_ros.core.irl.moirl import FIG3_ORDER, FIG3_PANELS, moirl
from moirl_ros.core.tasks import ARM_TASKS
from moirl_ros.output import write_json
import numpy as np

TASKS = ('pm1', 'pm2', 'pm3', 'kuka', 'kuka_changed')
ALGORITHMS = ('mo', 'is', 'pi2')
LABELS = {'mo': 'MO-IRL', 'is': 'IS-IRL', 'pi2': 'PI2-IRL'}

#: The paper's Tables I and III: cost under the hidden weights x 1e4 ('demo': w*.Phi*).
#: Its 'Changed Env.' row applies the weights learned on the same task to the moved scene.
PAPER_COST = {
    'pm1': {'mo': 0.5085, 'is': 0.5121, 'pi2': 1.8025, 'demo': 0.5036},
    'pm2': {'mo': 0.6061, 'is': 6.0114, 'pi2': 6.3888, 'demo': 0.5091},
    'pm3': {'mo': 0.5613, 'is': 0.5779, 'pi2': 6.0938, 'demo': 0.4970},
    'kuka': {'mo': 8.635, 'is': 8.949, 'pi2': 322.703, 'demo': 7.607},
    'kuka_changed': {'mo': 365.221, 'is': 394.249, 'pi2': 380.1662, 'demo': 182.584},
}
#: '+' in the paper's tables: did not converge to the target.
PAPER_MISSED = {('pm2', 'is'), ('pm2', 'pi2'), ('pm3', 'pi2'), ('kuka', 'pi2'),
                ('kuka_changed', 'pi2')}
#: The paper's Tables II and III: learning wall time (s), Intel i7-10750H.
PAPER_TIME = {'pm1': {'mo': 22.22, 'is': 34.53, 'pi2': 4.16},
              'pm2': {'mo': 10.14, 'is': 86.02, 'pi2': 9.58},
              'pm3': {'mo': 19.37, 'is': 92.68, 'pi2': 5.96},
              'kuka': {'mo': 22.39, 'is': 50.61, 'pi2': 100.41}}
#: Tasks whose paper row is a transfer (weights learned on 'kuka', rolled out there): beside
#: our learning in that scene they would compare two experiments; the transfer table has them.
PAPER_TRANSFER_ROWS = {'kuka_changed'}
#: The paper's sample counts (Sec. IV-B, Kuka) and MO-IRL iterations (Sec. IV-A).
PAPER_SAMPLES = {'kuka': {'mo': 14, 'is': 55, 'pi2': 20}}
PAPER_ITERATIONS = {'pm1': {'mo': 6}, 'pm2': {'mo': 2}, 'pm3': {'mo': 2}}


@dataclasses.dataclass(frozen=True)
class Curves:
    """Per-iteration figures of one run (the paper's Fig. 2 columns).

    Attributes:
        iteration: (K,) iteration numbers.
        feature_distance: (K,) ||Phi* - Phi_n|| / ||Phi*|| of the iteration's OC trajectory.
        cost_gap: (K,) |w_n . (Phi* - Phi_n)| / w_n . Phi*, under the learned weights.
        expert_cost_gap: (K,) w* . (Phi_n - Phi*) x 1e4, under the hidden weights.
    """

    iteration: np.ndarray
    feature_distance: np.ndarray
    cost_gap: np.ndarray
    expert_cost_gap: np.ndarray

    def to_json(self) -> dict:
        return {k: np.asarray(v).tolist() for k, v in dataclasses.asdict(self).items()}


def iteration_trajectories(algorithm: str, result) -> list[tuple[int, np.ndarray, Trajectory]]:
    """Return (iteration, weights, OC trajectory) of every iteration of a run.

    MO-IRL adds one sample per accepted step after tau_0 (a rejected step keeps the last);
    IS-IRL's samples end with one OC sample per iteration; PI2-IRL has one final solve.
    """
    samples = result.samples[0] if result.samples else ()
    out = []
    if algorithm == 'mo':
        k = 0
        for r in result.history:
            k += int(r.accepted)
            out.append((r.iteration, r.weights, samples[min(k, len(samples) - 1)]))
    elif algorithm == 'is':
        tail = samples[len(samples) - len(result.history):]
        out = [(r.iteration, r.weights, t) for r, t in zip(result.history, tail)]
    else:
        out = [(r.iteration, r.weights, result.trajectories[0]) for r in result.history[-1:]]
    return out


def curves(task, algorithm: str, result, demo: Trajectory) -> Curves:
    """Return the Fig. 2 figures of one run, from its iterations' OC trajectories."""
    ocp = task.make_ocp()
    phi_star = ocp.features(demo)
    w_star = task.expert_weights
    rows = []
    for it, w, traj in iteration_trajectories(algorithm, result):
        phi = ocp.features(traj)
        c = float(w @ phi_star)
        rows.append((it, feature_distance(phi_star, phi),
                     abs(float(w @ (phi_star - phi))) / c if c > 0 else np.nan,
                     1e4 * float(w_star @ (phi - phi_star))))
    arr = np.array(rows, dtype=float).reshape(-1, 4)
    return Curves(iteration=arr[:, 0], feature_distance=arr[:, 1], cost_gap=arr[:, 2],
                  expert_cost_gap=arr[:, 3])


def samples_used(result) -> int:
    """Count the trajectories the run sampled.

    MO-IRL: tau_0 and the accepted OC solutions; IS-IRL: the initial set and its OC samples;
    PI2-IRL: the initial set.
    """
    return sum(len(s) for s in result.samples)


def _entry(report, task, algorithm: str) -> dict:
    """Return the learn command's JSON keys plus the report's extras."""
    data = report.to_json()
    ocp = task.make_ocp()
    w_star = task.expert_weights
    demo_cost = float(w_star @ ocp.features(report.demonstration))
    cost = float(w_star @ ocp.features(report.evaluation.rollout.trajectory))
    data.update(
        samples=samples_used(report.result), cost_x1e4=1e4 * cost,
        demo_cost_x1e4=1e4 * demo_cost,
        reached_target=bool(report.evaluation.goal_distance < task.goal_tolerance),
        paper_cost_x1e4=PAPER_COST.get(task.name, {}).get(algorithm),
        paper_demo_cost_x1e4=PAPER_COST.get(task.name, {}).get('demo'),
        paper_reached_target=(None if task.name not in PAPER_COST
                              else (task.name, algorithm) not in PAPER_MISSED),
        paper_wall_time_s=PAPER_TIME.get(task.name, {}).get(algorithm))
    data['usable_time_s'], data['usable_iteration'] = time_to_usable(
        task, report.result, demo=report.demonstration, wall_time_s=report.wall_time_s)
    return data


def _transfer(source_reports: dict, target_task, *, seed: int) -> dict:
    """Return the paper's 'Changed Env.' row.

    Weights learned on the same task, rolled out in the changed scene (features match by
    position: pair (link i, box j) -> (link i, box j)).
    """
    out = {}
    demo = target_task.demonstration()
    for algo, rep in source_reports.items():
        ev = evaluate(target_task, rep.result.weights, rng=np.random.default_rng(seed),
                      n_rollouts=0, demo=demo)
        ocp = target_task.make_ocp()
        w_star = target_task.expert_weights
        out[algo] = {
            'cost_ratio': ev.cost_ratio, 'goal_distance': ev.goal_distance,
            'collisions': ev.collisions,
            'reached_target': bool(ev.goal_distance < target_task.goal_tolerance),
            'cost_x1e4': 1e4 * float(w_star @ ocp.features(ev.rollout.trajectory)),
            'demo_cost_x1e4': 1e4 * float(w_star @ ocp.features(demo)),
            'trajectory': ev.rollout.trajectory}
    return out


#: The task of the paper's Fig. 3, and the log-normal sigma of its perturbed experts here.
FIG3_TASK = 'pm2'
FIG3_SIGMA = 0.5


def fig3(*, n_experts: int = 5, seed: int = 0, method: str = 'default',
         progress: Callable[[str], None] | None = None) -> dict:
    """Run the paper's Fig. 3 ablation panels (a)-(e) on PM2, over expert weightings.

    Expert 0 is the task's own, the others each weight times exp(N(0, FIG3_SIGMA^2)). Per
    panel (moirl_ros.core.irl.moirl.FIG3_PANELS on ``task.irl_options(method)``): usable
    costs (metrics.usable), runs that reach the goal, runs without collision, and the cost
    ratio's median and range; then the paper's ordering (FIG3_ORDER), each pair checked as
    "at least as many usable costs".

    Raises:
        InvalidOptionsError: n_experts < 1.
    """
    from moirl_ros.core import scenes
    from moirl_ros.core.tasks import get_task
    from moirl_ros.core.tasks.pointmass import PointMassTask

    if n_experts < 1:
        raise InvalidOptionsError(f'n_experts must be >= 1, got {n_experts}')
    say = progress or (lambda line: None)
    base = get_task(FIG3_TASK)
    tasks = [base]
    for e in range(1, n_experts):
        w = scenes.perturbed_expert(base.scene.expert_weights,
                                    np.random.default_rng([seed, e]), sigma=FIG3_SIGMA)
        tasks.append(PointMassTask(dataclasses.replace(base.scene, expert_weights=w),
                                   name=FIG3_TASK))
    panels = {}
    for panel, (ablation, caption) in FIG3_PANELS.items():
        options = base.irl_options(method).ablation(ablation)
        ratios, n_usable, reached, free = [], 0, 0, 0
        for e, task in enumerate(tasks):
            demo = task.demonstration()
            result = moirl(demo, features=task.make_ocp(), options=options,
                           rng=np.random.default_rng([seed, e]))
            ev = evaluate(task, result.weights, rng=np.random.default_rng(seed), n_rollouts=0,
                          demo=demo)
            ratios.append(ev.cost_ratio)
            n_usable += usable(ev.rollout, ev.cost_ratio)
            reached += ev.goal_distance < task.goal_tolerance
            free += ev.collisions == 0
        panels[panel] = {'ablation': ablation, 'caption': caption, 'experts': len(tasks),
                         'usable': n_usable, 'reached_target': reached, 'collision_free': free,
                         'cost_ratio_median': float(np.median(ratios)),
                         'cost_ratio_min': float(np.min(ratios)),
                         'cost_ratio_max': float(np.max(ratios))}
        p = panels[panel]
        say(f'[fig3 {panel}] {caption:52s} usable {n_usable}/{len(tasks)}  reached {reached}  '
            f'collision-free {free}  ratio median {p["cost_ratio_median"]:.4f} '
            f'[{p["cost_ratio_min"]:.4f}, {p["cost_ratio_max"]:.4f}]')
    order = [{'better': a, 'worse': b,
              'holds': panels[a]['usable'] >= panels[b]['usable']} for a, b in FIG3_ORDER]
    say('[fig3] paper ordering: ' + ', '.join(
        f'{o["better"]} >= {o["worse"]} {"yes" if o["holds"] else "NO"}' for o in order))
    return {'task': FIG3_TASK, 'method': method, 'experts': n_experts, 'sigma': FIG3_SIGMA,
            'panels': panels, 'order': order, 'order_holds': all(o['holds'] for o in order)}


#: Names of sim_bridge.mujoco_sim.PATH_COLOURS, in order.
PATH_COLOUR_NAMES = ('red', 'blue', 'green', 'magenta', 'yellow')


def _render_kuka(task, demo: Trajectory, reports: dict, path: str) -> str:
    """Render a MuJoCo offscreen picture of the end-effector paths.

    The arm is at the demonstration's final configuration. With all three learners: PI2 red,
    MO blue, demonstration green, IS magenta (PATH_COLOURS order). Returns the legend.
    """
    from moirl_ros import plots
    order = [('pi2', None), ('mo', None), ('demo', demo), ('is', None)]
    paths = {}
    for name, traj in order:
        if traj is None:
            if name not in reports:
                continue
            traj = reports[name].evaluation.rollout.trajectory
        paths[LABELS.get(name, 'demonstration')] = task.ee_positions(traj)
    plots.render_task_paths(path, task, demo.xs[-1, :task.nq], paths,
                            title=f'{task.name}: end-effector paths of the rollouts from the '
                                  "demonstration's start")
    return ', '.join(f'{label} {c}' for label, c in zip(paths, PATH_COLOUR_NAMES))


def reproduce(out_dir: str, *, tasks: Sequence[str] = TASKS,
              algorithms: Sequence[str] = ALGORITHMS, seed: int = 0, n_rollouts: int = 8,
              render: bool = True, progress: Callable[[str], None] | None = None,
              joint_limits: bool = True, method: str = 'default',
              fig3_experts: int = 5) -> dict:
    """Run every task with every algorithm and write the report.

    Args:
        out_dir: directory for report.md, report.json and the PNGs (created).
        tasks: task names.
        algorithms: keys of api.ALGORITHMS.
        seed: seed of every run.
        n_rollouts: generalisation rollouts per run.
        render: write the MuJoCo render of the Kuka tasks.
        progress: called with one line per task/algorithm.
        joint_limits: False solves the Kuka tasks without their joint limits, as the paper
            (``moirl learn --no-joint-limits``); the point mass has none either way.
        method: MO-IRL's preset, 'default' or 'paper' (:data:`moirl_ros.api.METHODS`).
        fig3_experts: expert weightings of the Fig. 3 ablation panels (:func:`fig3`), run
            when the tasks include FIG3_TASK; 0 leaves them out.

    Returns:
        The report.json content.
    """
    for a in algorithms:
        if a not in api.ALGORITHMS:
            raise InvalidOptionsError(f'unknown algorithm {a!r}; known {list(api.ALGORITHMS)}')
    if method not in api.METHODS:
        raise InvalidOptionsError(f'unknown method {method!r}; known {list(api.METHODS)}')
    if not joint_limits and not set(tasks) & set(ARM_TASKS):
        raise InvalidOptionsError(f'no joint limits to leave out: none of {list(tasks)} has a '
                                  f'robot ({", ".join(ARM_TASKS)} have)')
    from moirl_ros import plots
    say = progress or (lambda line: None)
    os.makedirs(out_dir, exist_ok=True)
    data = {'seed': seed, 'joint_limits': joint_limits, 'method': method, 'tasks': {},
            'figures': {}, 'transfer': {}}
    all_reports = {}
    for name in tasks:
        reports = {}
        entry = {}
        for algo in algorithms:
            # The paper's tables: its per-pair obstacle features on the Kuka.
            arm = {'obstacle_features': 'per_pair'} if name in ARM_TASKS else {}
            rep = api.learn(name, seed=seed, algorithm=algo, n_rollouts=n_rollouts,
                            joint_limits=joint_limits or name not in ARM_TASKS,
                            method=method if algo == 'mo' else 'default', **arm)
            reports[algo] = rep
            entry[algo] = _entry(rep, rep.task, algo)
            cv = curves(rep.task, algo, rep.result, rep.demonstration)
            entry[algo]['curves'] = cv.to_json()
            e = entry[algo]
            say(f'[{name}] {LABELS.get(algo, algo):8s} {e["iterations"]:3d} it  '
                f'{e["wall_time_s"]:7.2f} s  samples {e["samples"]:3d}  cost ratio '
                f'{e["cost_ratio"]:9.4f}  goal {e["goal_distance"]:.3f} m  collisions '
                f'{e["collisions"]}  {"reached" if e["reached_target"] else "MISSED"} target'
                '  usable ' + ('never' if e['usable_time_s'] is None else
                               f'after {e["usable_time_s"]:.2f} s'))
        all_reports[name] = reports
        data['tasks'][name] = entry
        png = os.path.join(out_dir, f'iterations_{name}.png')
        plots.plot_iterations({a: entry[a]['curves'] for a in algorithms}, png,
                              title=f'{name}: iterations', labels=LABELS)
        data['figures'][f'iterations_{name}'] = os.path.basename(png)
        task = reports[algorithms[0]].task
        if render and hasattr(task, 'robot'):
            path = os.path.join(out_dir, f'render_{name}.png')
            try:
                legend = _render_kuka(task, reports[algorithms[0]].demonstration, reports,
                                      path)
                data['figures'][f'render_{name}'] = os.path.basename(path)
                data.setdefault('render_legend', {})[name] = legend
                say(f'[{name}] wrote {path}')
            except RenderError as exc:
                data['figures'][f'render_{name}'] = f'not rendered: {exc}'
                say(f'[{name}] render skipped: {exc}')
    if 'kuka' in all_reports and 'kuka_changed' in all_reports:
        target = all_reports['kuka_changed'][algorithms[0]].task
        tr = _transfer(all_reports['kuka'], target, seed=seed)
        data['transfer']['kuka->kuka_changed'] = {
            a: {k: v for k, v in d.items() if k != 'trajectory'} for a, d in tr.items()}
        say('[kuka->kuka_changed] ' + '  '.join(
            f'{LABELS.get(a, a)} ratio {d["cost_ratio"]:.3f}' for a, d in tr.items()))
    if fig3_experts and FIG3_TASK in tasks:
        data['fig3'] = fig3(n_experts=fig3_experts, seed=seed, method=method, progress=say)
    write_json(os.path.join(out_dir, 'report.json'), data)
    with open(os.path.join(out_dir, 'report.md'), 'w', encoding='utf-8') as fh:
        fh.write(markdown(data, algorithms))
    return data


# ---------------------------------------------------------------------------- markdown
def _f(value, fmt='.4f', missed=False) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '-'
    if fmt == '.4g' and abs(value) >= 1e4:
        fmt = '.0f'      # a table scaled by 1e4 reads 89850, not 8.985e+04
    return f'{value:{fmt}}' + ('+' if missed else '')


def _joint_limits_sentence(data: dict) -> str:
    """Return what report.md says about the Kuka's joint limits: nothing without a Kuka task."""
    if not set(data['tasks']) & set(ARM_TASKS):
        return '. '
    if data.get('joint_limits', True):
        return ". The Kuka problem keeps the joint limits; the paper's has none. "
    return (" (the Kuka tasks with `--no-joint-limits`). The Kuka problem is the paper's, "
            'without joint limits. ')


def markdown(data: dict, algorithms: Sequence[str] = ALGORITHMS) -> str:
    """report.md from the report.json content."""
    algs = list(algorithms)
    lab = [LABELS.get(a, a) for a in algs]
    tasks = data['tasks']
    lines = ['# MO-IRL vs IS-IRL vs PI2-IRL: ours next to the paper', '',
             f'seed {data["seed"]}; every run is one `moirl learn TASK --algorithm A`'
             + _joint_limits_sentence(data) +
             "Ours: our scenes and expert weights (not the paper's), so absolute costs "
             'differ; compare the ratios. `+` = did not reach the target '
             '(final goal distance >= the task tolerance).', '',
             '## Cost under the hidden weights (x 1e4) - paper Tables I and III', '',
             '| task | ' + ' | '.join(f'ours {x}' for x in lab) + ' | ours demo | '
             + ' | '.join(f'paper {x}' for x in lab) + ' | paper demo |',
             '|---' * (2 * len(algs) + 3) + '|']
    for name, entry in tasks.items():
        ours = [_f(entry[a]['cost_x1e4'], '.4g', not entry[a]['reached_target'])
                for a in algs]
        demo = _f(entry[algs[0]]['demo_cost_x1e4'], '.4g')
        pc = {} if name in PAPER_TRANSFER_ROWS else PAPER_COST.get(name, {})
        paper = [_f(pc.get(a), '.4f', (name, a) in PAPER_MISSED) for a in algs]
        lines.append(f'| {name} | ' + ' | '.join(ours) + f' | {demo} | ' + ' | '.join(paper)
                     + f' | {_f(pc.get("demo"))} |')
    lines += ['', '## Cost ratio w*.Phi / w*.Phi* (the comparable figure)', '',
              '| task | ' + ' | '.join(f'ours {x}' for x in lab) + ' | '
              + ' | '.join(f'paper {x}' for x in lab) + ' |',
              '|---' * (2 * len(algs) + 1) + '|']
    for name, entry in tasks.items():
        pc = {} if name in PAPER_TRANSFER_ROWS else PAPER_COST.get(name, {})
        paper = [_f(pc[a] / pc['demo'] if a in pc else None, '.3f',
                    (name, a) in PAPER_MISSED) for a in algs]
        lines.append(f'| {name} | ' + ' | '.join(
            _f(entry[a]['cost_ratio'], '.4f', not entry[a]['reached_target']) for a in algs)
            + ' | ' + ' | '.join(paper) + ' |')
    if set(tasks) & PAPER_TRANSFER_ROWS:
        lines += ['', 'kuka_changed above is learned from a demonstration in the moved scene. '
                  "The paper's 'Changed Env.' row is another experiment, weights learned on "
                  'the same task and rolled out in the moved scene: it is in the table below.']
    for key, tr in data.get('transfer', {}).items():
        pc = PAPER_COST['kuka_changed']
        lines += ['', f'Changed environment as the paper runs it ({key}: weights learned on '
                  'the same task, rolled out in the moved scene; obstacle weights map by '
                  'pair position):', '',
                  '| | ' + ' | '.join(lab) + ' | demo |', '|---' * (len(algs) + 2) + '|',
                  '| ours cost x 1e4 | ' + ' | '.join(
                      _f(tr[a]['cost_x1e4'], '.4g', not tr[a]['reached_target'])
                      for a in algs) + f' | {_f(tr[algs[0]]["demo_cost_x1e4"], ".4g")} |',
                  '| ours ratio | ' + ' | '.join(
                      _f(tr[a]['cost_ratio'], '.3f', not tr[a]['reached_target'])
                      for a in algs) + ' | 1 |',
                  '| ours collisions | ' + ' | '.join(str(tr[a]['collisions']) for a in algs)
                  + ' | - |',
                  '| paper ratio | ' + ' | '.join(
                      _f(pc[a] / pc['demo'], '.3f', ('kuka_changed', a) in PAPER_MISSED)
                      for a in algs) + ' | 1 |']
    lines += ['', '## Learning wall time (s) - paper Tables II and III', '',
              'Ours: this machine (2 shared cores, timings noisy); paper: i7-10750H.', '',
              '| task | ' + ' | '.join(f'ours {x}' for x in lab) + ' | '
              + ' | '.join(f'paper {x}' for x in lab) + ' |',
              '|---' * (2 * len(algs) + 1) + '|']
    for name, entry in tasks.items():
        lines.append(f'| {name} | ' + ' | '.join(_f(entry[a]['wall_time_s'], '.2f')
                                                 for a in algs) + ' | ' + ' | '.join(
            _f(PAPER_TIME.get(name, {}).get(a), '.2f') for a in algs) + ' |')
    lines += ['', '## Time to a usable cost (s)', '',
              'The learning time until the end of the first iteration from which the '
              "weights, solved cold from the demonstration's start, reach the goal without "
              'collision, within the joint limits, at a cost ratio below 1.1, up to the '
              'weights returned (in brackets: that iteration); never: the returned weights '
              'do not. This is how "faster" is read here: a learner that returns sooner '
              'with a cost that fails the task has not learned faster.', '',
              '| task | ' + ' | '.join(lab) + ' |', '|---' * (len(algs) + 1) + '|']
    for name, entry in tasks.items():
        lines.append(f'| {name} | ' + ' | '.join(
            'never' if entry[a]['usable_time_s'] is None
            else f'{entry[a]["usable_time_s"]:.2f} ({entry[a]["usable_iteration"]})'
            for a in algs) + ' |')
    lines += ['', '## Per run', '',
              "Cost ratio: the learned weights solved from standing still (the paper's "
              'measure, as above); from demo: the same weights warm-started from the '
              'demonstration, as mpc_node plans. They differ where the cold solve finds '
              'another local optimum than the demonstration (docs/design/joint_limits.md).',
              '',
              '| task | algorithm | iterations | OC solves | samples (paper) | wall [s] | '
              'cost ratio | from demo | feature dist. | goal dist. [m] | reached target | '
              'collisions | outside the joint limits [rad] | generalisation | stopped |',
              '|---' * 15 + '|']
    for name, entry in tasks.items():
        for a in algs:
            e = entry[a]
            ps = PAPER_SAMPLES.get(name, {}).get(a)
            pit = PAPER_ITERATIONS.get(name, {}).get(a)
            lines.append(
                f'| {name} | {LABELS.get(a, a)} | {e["iterations"]}'
                + (f' ({pit})' if pit else '') + f' | {e["oc_solves"]} | {e["samples"]}'
                + (f' ({ps})' if ps else '') + f' | {e["wall_time_s"]:.2f} | '
                f'{e["cost_ratio"]:.4f} | {e["guided_cost_ratio"]:.4f} | '
                f'{e["feature_distance"]:.4f} | '
                f'{e["goal_distance"]:.3f} | {"yes" if e["reached_target"] else "no"} | '
                f'{e["collisions"]} | {_f(e["joint_limit_violation"], ".3f")} | '
                f'{_f(e["generalization_success_rate"], ".0%")} | '
                f'{e["message"]} |')
    if 'fig3' in data:
        f3 = data['fig3']
        lines += ['', f"## Fig. 3: the ablation panels on {f3['task'].upper()}", '',
                  f"MO-IRL ({f3['method']} options) over {f3['experts']} expert weightings "
                  f"(the task's, then log-normal sigma {f3['sigma']:g}); usable: the cold "
                  'rollout reaches the goal without collision at a cost ratio < 1.1.', '',
                  '| panel | as the paper | usable | reached | collision-free | '
                  'ratio median [min, max] |', '|---|---|---|---|---|---|']
        for panel, p in f3['panels'].items():
            lines.append(f"| ({panel}) | {p['caption']} | {p['usable']}/{p['experts']} | "
                         f"{p['reached_target']} | {p['collision_free']} | "
                         f"{p['cost_ratio_median']:.4f} [{p['cost_ratio_min']:.4f}, "
                         f"{p['cost_ratio_max']:.4f}] |")
        lines += ['', "The paper's ordering (usable costs): " + ', '.join(
            f"({o['better']}) >= ({o['worse']}) {'holds' if o['holds'] else 'does NOT hold'}"
            for o in f3['order']) + '.']
    lines += ['', '## Figures', '']
    for key, value in data['figures'].items():
        if value.endswith('.png'):
            lines.append(f'![{key}]({value})')
        else:
            lines.append(f'- {key}: {value}')
        lines.append('')
    for name, legend in data.get('render_legend', {}).items():
        lines.append(f'Render {name}: end-effector paths of the rollouts from the '
                     f"demonstration's start, {legend}; the arm at the demonstration's "
                     'final configuration.')
        lines.append('')
    return '\n'.join(lines) + '\n'
