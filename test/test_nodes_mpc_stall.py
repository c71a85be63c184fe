"""mpc_node stalled mid-task (a busy machine) over real DDS around a real sim_node.

Once in `make demo` the expert's process did nothing for 0.35 s right after it started the
task: sim_node held the arm (no commands for 0.2 s), and when the node came back only 0.65 s
of the 1 s task were left. The rushed rest of the motion went through the pillar and the
demonstration had 9 collisions. A stall now pauses the task clock (max_tick_gap_s). Here the
stall is real: SIGSTOP on the node's process. Own processes, so it runs after (not beside)
test_nodes_mpc's module-scoped loop.
"""

from __future__ import annotations

import signal
import time

from moirl_ros import conversions
from moirl_ros.core.tasks import get_task
from moirl_ros.core.weights import save_weights_file
from ros_helpers import DISCOVERY_TIMEOUT_S, process
from test_nodes_mpc import (GOAL_TOLERANCE_M, MPC_NODE, REACH_TIMEOUT_S, SCENE_FILE, SIM_NODE,
                            Loop, Probe, motion, positions)

STALL_S = 0.5


def test_a_node_stalled_after_the_start_finishes_the_task_without_collision(tmp_path):
    expert = get_task('kuka', scene=str(SCENE_FILE))
    weights_file = tmp_path / 'expert_weights.yaml'
    save_weights_file(weights_file, expert.feature_names, expert.expert_weights)
    sim_log, mpc_log = tmp_path / 'sim_node.log', tmp_path / 'mpc_node.log'
    probe = Probe()
    try:
        with process([SIM_NODE, '--ros-args', '-p', f'scene_file:={SCENE_FILE}'],
                     log_path=sim_log) as sim:
            loop = Loop(probe, sim, None, sim_log, mpc_log)
            loop.wait(lambda: probe.scene is not None and probe.states,
                      'sim_node to publish the scene and joint states',
                      timeout=DISCOVERY_TIMEOUT_S + 15)
            loop.task = conversions.task_from_scene_msg(probe.scene, task='kuka')
            with process([MPC_NODE, '--ros-args', '-p', f'weights_file:={weights_file}'],
                         log_path=mpc_log) as mpc:
                loop.mpc = mpc
                loop.wait(lambda: loop.mpc_log_has('; starting'), 'mpc_node to start the task',
                          timeout=DISCOVERY_TIMEOUT_S + 15)
                start = time.monotonic()
                time.sleep(0.03)  # a few ticks into the task
                mpc.send_signal(signal.SIGSTOP)
                try:
                    time.sleep(STALL_S)
                finally:
                    mpc.send_signal(signal.SIGCONT)
                loop.wait(lambda: loop.ee_goal_distance(probe.states[-1][1]) < GOAL_TOLERANCE_M,
                          f'the end effector within {GOAL_TOLERANCE_M * 100:g} cm of the goal',
                          timeout=REACH_TIMEOUT_S + STALL_S)
                reached = probe.states[-1][0]
    finally:
        probe.close()
    qs = positions(loop, start - 0.1, reached)
    clearance = loop.task.clearance(motion(qs))
    print(f'goal reached {reached - start:.2f} s after the start; smallest capsule-box '
          f'clearance {clearance.min() * 1e3:.1f} mm')
    assert loop.task.collisions(motion(qs)) == 0, \
        f'a capsule penetrates a box by {-clearance.min() * 1e3:.1f} mm\n{loop.logs()}'
    assert 'penetrates' not in sim_log.read_text(errors='replace'), loop.logs()
    log = mpc_log.read_text(errors='replace')
    waited = [line for line in log.splitlines() if 'the task clock waited' in line]
    assert len(waited) == 1, log
    assert float(waited[0].split('waited ')[1].split(' s')[0]) > STALL_S - 0.15, waited
