#!/usr/bin/env python3
"""The learner MPC of `make demo` runs, planned from standing still and from the demonstration.

For each run directory (default runs/latest) it takes the demonstration
(trajectories.npz) and the learned weights (irl_state/weights.json) and closes the loop in
MuJoCo offline, with the controller's real solve times as latency (bench_mpc.closed_loop):
the learned weights with the first plan from standing still, the same weights with the
first plan from the demonstration (mpc_node's guide_with_demonstration), and the expert's
weights from standing still for reference, all holding the goal after the task time with
the terminal terms as a rate (mpc_node's default), and the guided case once more with the
running terms only (hold_terminal_cost off). Prints per case the cost of the executed motion
under the hidden weights over the demonstration's (the demo's `cost_ratio`), the final
goal distance, capsule-box collision knots and the highest end-effector point (over the
pillar: about 0.6 m; in front of it: about 0.45 m). Then where the receding hold after the
task time settles with the running terms only (the fixed point of re-planning a
hold_horizon_s window from the first knot of the last plan, from the demonstration's last
state at rest): with the expert's weights, the learned ones, and the expert's with only the
learned control weight.

    python bench/bench_guide.py [RUN_DIR ...] [--knots 20] [--seconds 2.5]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from bench_mpc import closed_loop, executed_trajectory
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
from moirl_ros.learning_state import LearningState
import numpy as np


def hold_fixed_point(task, weights, x, *, knots: int, hold_s: float = 0.5,
                     rounds: int = 60) -> float:
    """Goal distance (m) where re-planning the hold window settles, starting from x."""
    ocp = task.make_ocp(x0=x, horizon=knots, dt=hold_s / knots)
    for _ in range(rounds):
        x = ocp.solve(weights, x0=x, max_iter=100, tol=1e-10).trajectory.xs[1]
    return task.goal_distance(Trajectory(xs=x[None], us=np.zeros((0, task.nq)), dt=1.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('runs', nargs='*', type=pathlib.Path, default=[pathlib.Path('runs/latest')])
    ap.add_argument('--knots', type=int, default=20, help='mpc_node knots (default 20)')
    ap.add_argument('--seconds', type=float, default=2.5, help='execution (demo: 2.5 s)')
    ap.add_argument('--scene', default=str(pathlib.Path(__file__).resolve().parent.parent
                                           / 'config' / 'kuka.yaml'))
    args = ap.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / 'trajectories.npz').exists()]
    if missing:
        print(f'no make demo run in {missing}: run make demo first (skipped)')
        return 0
    task = get_task('kuka', scene=args.scene)
    print(f'{"run":24s} {"case":30s} {"cost ratio":>10} {"goal mm":>8} {"coll":>5} '
          f'{"max z m":>8}')
    for run in args.runs:
        arrays = np.load(run / 'trajectories.npz')
        demo = Trajectory(xs=arrays['demo_xs'], us=arrays['demo_us'], dt=float(arrays['dt']))
        record = LearningState(run / 'irl_state').load_weights()
        ocp = task.make_ocp(x0=demo.xs[0], horizon=demo.horizon)
        learned = ocp.weights_from_dict(dict(zip(record['feature_names'], record['values'])))
        demo_cost = float(task.expert_weights @ ocp.features(demo))
        span = demo.horizon * demo.dt
        for case, weights, guide, hold_terminal in (
                ('learned, from standing still', learned, None, True),
                ('learned, from the demonstration', learned, demo, True),
                ('  the same, running-only hold', learned, demo, False),
                ('expert, from standing still', task.expert_weights, None, True)):
            _, goal, _, samples = closed_loop(
                task, horizon=args.knots, rate=100.0, seconds=args.seconds, sqp_iterations=1,
                min_horizon=0.2, hold_horizon=0.5, weights=weights, duration=span,
                q0=demo.xs[0, :task.nq], guide=guide, hold_terminal_cost=hold_terminal)
            executed = executed_trajectory(samples, demo.dt)
            first = Trajectory(xs=executed.xs[:demo.horizon + 1],
                               us=executed.us[:demo.horizon], dt=demo.dt)
            ratio = float(task.expert_weights @ ocp.features(first)) / demo_cost
            print(f'{run.resolve().name:24s} {case:30s} {ratio:>10.3f} {goal * 1e3:>8.1f} '
                  f'{task.collisions(executed):>5d} '
                  f'{task.ee_positions(executed)[:, 2].max():>8.3f}', flush=True)
        rest = demo.xs[-1].copy()
        rest[task.nq:] = 0.0
        mixed = np.array(task.expert_weights, dtype=float)
        ureg = list(ocp.feature_names).index('running/ureg')
        # The learned weights at the expert's scale (the OC ignores the scale of w).
        goal = list(ocp.feature_names).index('terminal/goal')
        mixed[ureg] = learned[ureg] * mixed[goal] / learned[goal]
        hold = {name: hold_fixed_point(task, w, rest, knots=args.knots) * 1e3
                for name, w in (('expert', task.expert_weights), ('learned', learned),
                                ('expert with the learned control weight', mixed))}
        print(f'{run.resolve().name:24s} hold settles '
              + ', '.join(f'{v:.1f} mm ({k})' for k, v in hold.items()), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
