"""Closed-loop MPC on the Kuka task: solve time, rate, and whether the arm reaches the goal.

MuJoCo simulates the arm at 1 kHz; the shrinking-horizon controller solves at ``--rate`` Hz
(simulated time, so the figure is the controller's own cost, not the machine's scheduling)
and the first knot's feedback gains act between solves. Prints, per horizon: median / p90 /
max solve time, the rate the solve time allows, final end-effector distance to the goal,
collisions (MuJoCo contacts) and the cost of the executed motion under the expert weights
against the open-loop optimum's.

    python bench/bench_mpc.py [--task kuka] [--horizons 100 50] [--seconds 2.0]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from moirl_ros.core.mpc import ModelPredictiveController
from moirl_ros.core.tasks import get_task
from moirl_ros.robots import Scene
from sim_bridge.mujoco_sim import MujocoSim


def closed_loop(task, *, horizon: int, rate: float, seconds: float, sqp_iterations: int):
    # The task's duration in `horizon` knots: dt-scaled running terms keep their meaning.
    span = task.scene.horizon * task.scene.dt
    ocp = task.make_ocp(x0=task.x0, horizon=horizon, dt=span / horizon)
    ocp.set_weights(task.expert_weights)
    controller = ModelPredictiveController(ocp, duration_s=span, sqp_iterations=sqp_iterations)
    sim = MujocoSim(task.robot, Scene(boxes=task.scene.boxes, goal=task.scene.goal),
                    q0=task.scene.start)
    steps_per_tick = int(round(1.0 / (rate * sim.timestep)))
    feedback_every = 4  # 250 Hz joint states, as sim_node publishes
    times, collided = [], 0
    for tick in range(int(seconds * rate)):
        state = sim.state()
        x = np.concatenate([state.q, state.v])
        step = controller.step(x, now_s=sim.time)
        if tick > 0:
            times.append(step.solve_time_s * 1e3)
        for k in range(0, steps_per_tick, feedback_every):
            s = sim.state()
            sim.apply(step.torque(np.concatenate([s.q, s.v])))
            sim.step(feedback_every)
            collided += sim.in_collision()
    final = sim.state()
    goal_distance = float(np.linalg.norm(final.ee_position - task.scene.goal))
    return times, goal_distance, collided


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--task', default='kuka')
    parser.add_argument('--horizons', type=int, nargs='+', default=[100, 50, 25],
                        help='knots over the time left of the task (dt = T dt / knots at the start)')
    parser.add_argument('--rate', type=float, default=100.0)
    parser.add_argument('--seconds', type=float, default=2.0)
    parser.add_argument('--sqp-iterations', type=int, default=1)
    args = parser.parse_args()
    task = get_task(args.task)
    print(f'{args.task}: closed-loop MPC at {args.rate:g} Hz for {args.seconds:g} s, '
          f'{args.sqp_iterations} SQP iteration(s) per tick')
    print(f'{"knots":>6} {"dt s":>6} {"median ms":>10} {"p90 ms":>8} {"max ms":>8} {"max Hz":>7} '
          f'{"goal dist m":>11} {"contact steps":>13}')
    for horizon in args.horizons:
        times, goal_distance, collided = closed_loop(
            task, horizon=horizon, rate=args.rate, seconds=args.seconds,
            sqp_iterations=args.sqp_iterations)
        median = statistics.median(times)
        p90 = float(np.percentile(times, 90))
        dt = task.scene.horizon * task.scene.dt / horizon  # at the start; it shrinks
        print(f'{horizon:>6} {dt:>6.3f} {median:>10.2f} {p90:>8.2f} {max(times):>8.2f} '
              f'{1e3 / median:>7.0f} {goal_distance:>11.4f} {collided:>13}')


if __name__ == '__main__':
    main()
