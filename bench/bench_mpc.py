"""Closed-loop MPC on the Kuka task: solve time, rate, and whether the arm reaches the goal.

MuJoCo simulates the arm at 1 kHz; the shrinking-horizon controller solves at ``--rate`` Hz
(simulated time, so the figure is the controller's own cost, not the machine's scheduling)
and the first knot's feedback gains act between solves. Prints, per horizon: median / p90 /
max solve time, the rate the solve time allows, final end-effector distance to the goal,
collisions (MuJoCo contact steps and capsule-box knots), the cost of the executed motion's
first T knots under the expert weights against the open-loop optimum's (the demonstration),
and how far the executed motion leaves the joint limits (rad).
Each horizon runs twice: holding the goal after the task time with the terminal terms paid
as a rate (hold 'terminal', the default) and with the running terms only ('running').

With --joint-limits both, each row also runs without the Kuka's joint-limit penalty (the
paper's problem), side by side.

    python bench/bench_mpc.py [--task kuka] [--horizons 100 50] [--seconds 2.0]
                              [--joint-limits on|off|both]
"""

from __future__ import annotations

import argparse
import statistics

from moirl_ros.core.demo import Trajectory
from moirl_ros.core.mpc import ModelPredictiveController
from moirl_ros.core.tasks import ARM_TASKS, get_task
from moirl_ros.robots import Scene
import numpy as np
from sim_bridge.mujoco_sim import MujocoSim


def closed_loop(task, *, horizon: int, rate: float, seconds: float, sqp_iterations: int,
                min_horizon: float, hold_horizon: float | None = None, weights=None,
                duration: float | None = None, q0=None, guide=None,
                hold_terminal_cost: bool = True):
    """Run the controller against MuJoCo with its real solve times as latency.

    A solve started at simulated time t acts from t + (its wall time) on; until then the
    previous plan's feedback law drives the arm, as in mpc_node. The next solve starts at the
    next tick of the rate, or when the previous one finishes if it overran.

    Args:
        weights: (n_features,) cost weights; default the task's expert weights.
        duration: task duration (s); default the task's T dt.
        q0: (nq,) start configuration; default the scene's.
        guide: Trajectory for the first plan's initial guess (as mpc_node's
            guide_with_demonstration); default standing still.
        hold_terminal_cost: ModelPredictiveController's option of that name.
    """
    # The task's duration in `horizon` knots: dt-scaled running terms keep their meaning.
    span = task.scene.horizon * task.scene.dt if duration is None else duration
    q0 = task.scene.start if q0 is None else np.asarray(q0, dtype=float)
    ocp = task.make_ocp(x0=task.x0, horizon=horizon, dt=span / horizon)
    ocp.set_weights(task.expert_weights if weights is None else weights)
    controller = ModelPredictiveController(ocp, duration_s=span, sqp_iterations=sqp_iterations,
                                           min_horizon_s=min_horizon,
                                           hold_horizon_s=hold_horizon,
                                           hold_terminal_cost=hold_terminal_cost)
    sim = MujocoSim(task.robot, Scene(boxes=task.scene.boxes, goal=task.scene.goal), q0=q0)
    feedback_every = 4  # the torque is updated at 250 Hz, the rate sim_node publishes at
    period = 1.0 / rate
    x = np.concatenate([sim.state().q, sim.state().v])
    active, plan_time = controller.prepare(x, guide=guide), 0.0
    times, contact_steps, samples = [], 0, []
    next_tick = 0.0
    while sim.time < seconds:
        state = sim.state()
        x = np.concatenate([state.q, state.v])
        step = controller.step(x, now_s=sim.time)
        times.append(step.solve_time_s * 1e3)
        ready = sim.time + step.solve_time_s
        next_tick = max(next_tick + period, ready)
        while sim.time < next_tick - 1e-9:
            if sim.time >= ready - 1e-9 and active is not step:
                active, plan_time = step, sim.time - step.solve_time_s
            s = sim.state()
            tau = active.torque(np.concatenate([s.q, s.v]), s.time - plan_time)
            samples.append((s.time, s.q, s.v, tau))
            sim.apply(tau)
            sim.step(feedback_every)
            contact_steps += sim.in_collision()
    final = sim.state()
    goal_distance = float(np.linalg.norm(final.ee_position - task.scene.goal))
    return times, goal_distance, contact_steps, samples


def executed_trajectory(samples, dt: float) -> Trajectory:
    """Return the closed-loop motion on the task's knots (zero-order hold of the torques)."""
    t = np.array([s[0] for s in samples])
    knots = np.arange(0.0, t[-1], dt)
    idx = np.searchsorted(t, knots, side='right') - 1
    xs = np.array([np.concatenate([samples[i][1], samples[i][2]]) for i in idx])
    us = np.array([samples[i][3] for i in idx[:-1]])
    return Trajectory(xs=xs, us=us, dt=dt)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--task', default='kuka', choices=ARM_TASKS)
    parser.add_argument('--horizons', type=int, nargs='+', default=[100, 50, 25],
                        help='knots over the time left of the task (dt = T dt / knots at start)')
    parser.add_argument('--rate', type=float, default=100.0)
    parser.add_argument('--seconds', type=float, default=2.0)
    parser.add_argument('--sqp-iterations', type=int, default=1)
    parser.add_argument('--min-horizon', type=float, default=0.2,
                        help='shortest plan span (mpc_node default 0.2)')
    parser.add_argument('--hold-horizon', type=float, default=0.5,
                        help='span once less than that is left (mpc_node default 0.5)')
    parser.add_argument('--joint-limits', choices=('on', 'off', 'both'), default='on',
                        help="the Kuka's joint-limit penalty in the MPC problem; 'both' runs "
                        'each row with and without it, side by side')
    args = parser.parse_args()
    print(f'{args.task}: closed-loop MPC at {args.rate:g} Hz for {args.seconds:g} s, '
          f'{args.sqp_iterations} SQP iteration(s) per tick')
    limits = {'on': (True,), 'off': (False,), 'both': (True, False)}[args.joint_limits]
    tasks = {on: get_task(args.task, **({} if on else {'joint_limits': None}))
             for on in limits}
    print(f'{"knots":>6} {"hold":>9} {"limits":>6} {"dt s":>6} {"median ms":>10} '
          f'{"p90 ms":>8} {"max ms":>8} {"max Hz":>7} {"goal dist m":>11} {"mj contacts":>11} '
          f'{"capsule coll.":>13} {"cost ratio":>10} {"outside rad":>11}')
    rows = ((h, on, lim) for h in args.horizons for on in (True, False) for lim in limits)
    for horizon, hold_terminal, limited in rows:
        task = tasks[limited]
        demo = task.demonstration()
        ocp = task.make_ocp(x0=task.x0)
        demo_cost = float(task.expert_weights @ ocp.features(demo))
        times, goal_distance, contacts, samples = closed_loop(
            task, horizon=horizon, rate=args.rate, seconds=args.seconds,
            sqp_iterations=args.sqp_iterations, min_horizon=args.min_horizon,
            hold_horizon=args.hold_horizon, hold_terminal_cost=hold_terminal)
        executed = executed_trajectory(samples, task.scene.dt)
        first = Trajectory(xs=executed.xs[:demo.horizon + 1], us=executed.us[:demo.horizon],
                           dt=demo.dt)
        ratio = float(task.expert_weights @ ocp.features(first)) / demo_cost
        median = statistics.median(times)
        p90 = float(np.percentile(times, 90))
        dt = task.scene.horizon * task.scene.dt / horizon  # at the start; it shrinks
        hold = 'terminal' if hold_terminal else 'running'
        print(f'{horizon:>6} {hold:>9} {"on" if limited else "off":>6} {dt:>6.3f} '
              f'{median:>10.2f} {p90:>8.2f} {max(times):>8.2f} {1e3 / median:>7.0f} '
              f'{goal_distance:>11.4f} {contacts:>11} {task.collisions(executed):>13} '
              f'{ratio:>10.3f} {task.limit_violation(executed):>11.3f}', flush=True)


if __name__ == '__main__':
    main()
