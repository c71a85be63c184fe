#!/usr/bin/env python3
"""mpc_node stalled just after it starts the task: collisions with and without the clock cap.

A busy machine once stopped the expert's process for 0.35 s right after it started in
`make demo`; the rest of the 1 s task, rushed, went through the pillar. Here the stall is
real: sim_node and mpc_node (the expert's weights) run as processes over DDS, and the node
gets SIGSTOP a few ticks after it logs the start of the task, then SIGCONT after --stalls
seconds. Each stall runs with the task clock uncapped (``max_tick_gap_s:=0``, the earlier
behaviour) and capped (the default 0.1 s). Prints, per run: the capsule-box collision knots
of the executed motion (from the joint states, at the task's dt), sim_node's own count of
physics ticks in contact, the goal distance at the end, and how long the node said the task
clock waited.

    python bench/bench_mpc_stall.py [--stalls 0 0.35 0.6] [--seconds 3]
"""

from __future__ import annotations

import argparse
import pathlib
import re
import signal
import sys
import tempfile
import time

from moirl_ros.core.tasks import get_task
from moirl_ros.core.weights import save_weights_file
from moirl_ros.ros_domain import use_local_domain
from moirl_ros.teaching_demo import executed_motion, Observer, Processes, ROOT

#: After the node logs the start of the task: a few ticks into the motion.
STALL_AFTER_S = 0.03


def run_once(task, scene: pathlib.Path, weights: pathlib.Path, logs: pathlib.Path, *,
             stall_s: float, max_tick_gap_s: float, seconds: float,
             target: str = 'mpc') -> dict:
    """One sim_node + mpc_node run with a stall; the figures of its executed motion."""
    for old in logs.glob('*.log'):
        old.unlink()
    processes, observer = Processes(logs), Observer()
    ros = ['--ros-args', '--log-level', 'info']
    try:
        processes.start('sim', 'sim_node', *ros, '-p', f'scene_file:={scene}')
        observer.wait(lambda: observer.scene is not None and observer.joint_state_count > 125,
                      timeout=60, what='the simulation', processes=processes)
        observer.recording = True
        processes.start('mpc', 'mpc_node', *ros, '-p', f'weights_file:={weights}',
                        '-p', f'max_tick_gap_s:={max_tick_gap_s}')
        stalled = processes.running[target]
        mpc_log = logs / 'mpc.log'
        observer.wait(lambda: '; starting' in mpc_log.read_text(errors='replace'), timeout=60,
                      what='mpc_node to start the task', processes=processes)
        if stall_s:
            time.sleep(STALL_AFTER_S)
            stalled.send_signal(signal.SIGSTOP)
            try:
                time.sleep(stall_s)
            finally:
                stalled.send_signal(signal.SIGCONT)
        started = time.monotonic()
        observer.wait(lambda: time.monotonic() - started > seconds, timeout=seconds + 30,
                      what='the run', processes=processes)
        with observer.lock:
            samples = list(observer.joint_states)
    finally:
        processes.stop_all()
        observer.close()
    motion = executed_motion(task, samples, dt=task.scene.dt)
    sim_text = (logs / 'sim.log').read_text(errors='replace')
    contact = re.search(r'(\d+) ticks in contact', sim_text)
    waited = re.findall(r'the task clock waited ([0-9.]+) s', mpc_log.read_text(errors='replace'))
    return {'collisions': task.collisions(motion),
            'contact_ticks': int(contact.group(1)) if contact else -1,
            'goal_mm': task.goal_distance(motion) * 1e3,
            'waited_s': sum(float(w) for w in waited)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--stalls', type=float, nargs='+', default=[0.0, 0.35, 0.6])
    ap.add_argument('--seconds', type=float, default=3.0,
                    help='run time after the stall (the task is 1 s long)')
    ap.add_argument('--scene', type=pathlib.Path, default=ROOT / 'config' / 'kuka.yaml')
    ap.add_argument('--target', choices=('mpc', 'sim'), default='mpc',
                    help='the process that stalls: mpc_node, or sim_node (a simulation '
                    'that falls behind)')
    args = ap.parse_args(argv)
    use_local_domain()
    task = get_task('kuka', scene=str(args.scene))
    print('stall s  max_tick_gap_s  collision knots  sim ticks in contact  goal mm  '
          'clock waited s')
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / 'logs').mkdir()
        weights = tmp / 'expert.yaml'
        save_weights_file(weights, task.feature_names, task.expert_weights)
        for stall in args.stalls:
            for gap in (0.0, 0.1):
                r = run_once(task, args.scene, weights, tmp / 'logs', stall_s=stall,
                             max_tick_gap_s=gap, seconds=args.seconds, target=args.target)
                label = 'off' if gap == 0 else f'{gap:g}'
                print(f'{stall:7.2f}  {label:>14}  {r["collisions"]:15d}  '
                      f'{r["contact_ticks"]:20d}  {r["goal_mm"]:7.1f}  {r["waited_s"]:14.3f}',
                      flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
