#!/usr/bin/env python3
"""mpc_node's real rate over DDS: sim_node and mpc_node as processes, the expert's weights.

Where bench_mpc.py measures the controller against simulated time, this one measures the
node as users run it: sim_node publishes /joint_states at 250 Hz on the wall clock, mpc_node
solves at its default rate_hz (100) and horizon, and its /diagnostics give the solves per
second and the solve times, window by window. Prints every window, then: the rate over the
whole run (solves / seconds after the first solve), the median solve time, the end-effector
distance to the goal at the end and the collisions (capsule-box, from the joint states).
``--load`` adds the rest of the teaching demo's subscribers (a bag recorder of the experiment
topics), as in ``make demo``.

    python bench/bench_mpc_node.py [--seconds 8] [--load]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

from moirl_ros.core.tasks import get_task
from moirl_ros.core.weights import save_weights_file
from moirl_ros.ros_domain import use_local_domain
from moirl_ros.teaching_demo import (BAG_TOPICS, executed_motion, mpc_rate_hz, Observer, Processes,
                                     ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=8.0)
    ap.add_argument('--scene', type=pathlib.Path, default=ROOT / 'config' / 'kuka.yaml')
    ap.add_argument('--load', action='store_true', help="add make demo's bag recorder")
    args = ap.parse_args(argv)
    use_local_domain()
    task = get_task('kuka', scene=str(args.scene))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / 'logs').mkdir()
        weights = tmp / 'expert.yaml'
        save_weights_file(weights, task.feature_names, task.expert_weights)
        processes, observer = Processes(tmp / 'logs'), Observer()
        ros = ['--ros-args', '--log-level', 'warn']
        try:
            processes.start('sim', 'sim_node', *ros, '-p', f'scene_file:={args.scene}')
            if args.load:
                processes.start('bag', 'moirl', 'record', str(tmp / 'bag'),
                                '--topics', *BAG_TOPICS)
            observer.recording = True
            processes.start('mpc', 'mpc_node', *ros, '-r', '__node:=learner_mpc',
                            '-p', f'weights_file:={weights}')
            observer.wait(lambda: observer.first_command_time is not None, timeout=60,
                          what='the first command', processes=processes)
            observer.wait(lambda: time.monotonic() - observer.first_command_time
                          > args.seconds, timeout=args.seconds + 30, what='the run',
                          processes=processes)
            with observer.lock:
                windows = list(observer.diagnostics)
                samples = list(observer.joint_states)
        finally:
            processes.stop_all()
            observer.close()
    for i, w in enumerate(windows):
        print(f'window {i:2d}: {w["rate_hz"]:6.1f} Hz, {w["solves"]:4.0f} solves, median '
              f'{w["median_solve_ms"]:.2f} ms, max {w["max_solve_ms"]:.2f} ms')
    full = windows[1:]  # the first window starts at the cold solve, part of a second
    motion = executed_motion(task, samples, dt=task.scene.dt)
    print(f'\nmpc_node at the default rate_hz 100 and knots 20, {args.seconds:g} s'
          f'{" with the bag recorder" if args.load else ""}:')
    print(f'  rate over {len(full)} full windows          {mpc_rate_hz(full):.1f} Hz '
          f'({sum(w["solves"] for w in full):.0f} solves)')
    print(f'  rate, lowest window                {min(w["rate_hz"] for w in full):.1f} Hz')
    print(f'  median solve                       '
          f'{statistics.median(w["median_solve_ms"] for w in windows):.2f} ms')
    print(f'  goal distance at the end           {task.goal_distance(motion) * 1e3:.1f} mm')
    print(f'  collisions (capsule-box knots)     {task.collisions(motion)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
