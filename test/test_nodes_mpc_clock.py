"""mpc_node's task clock over real DDS around a real sim_node: a stall, simulated time.

Once in `make demo` the expert's process did nothing for 0.35 s right after it started the
task: sim_node held the arm (no commands for 0.2 s), and when the node came back only 0.65 s
of the 1 s task were left. The rushed rest of the motion went through the pillar and the
demonstration had 9 collisions. A stall now pauses the task clock (max_tick_gap_s); here the
stall is real, SIGSTOP on the node's process. And the task runs on the node's clock, so with
use_sim_time it follows a simulation slower than real time. And a plan older than
max_tick_gap_s gives no feedback torque: its gains sent an arm suddenly somewhere else (a
restarted simulation) 68 Nm; and an arm back far from the plan restarts the task (the hold's
short plan from there went 10 mm into a box). Own processes, so it runs after (not beside)
test_nodes_mpc's module-scoped loop.
"""

from __future__ import annotations

import signal
import time

from moirl_ros.core.tasks import get_task
import numpy as np
import pytest
from ros_helpers import DISCOVERY_TIMEOUT_S, log_stamp
from sensor_msgs.msg import JointState
from test_nodes_mpc import (GOAL_TOLERANCE_M, motion, positions, REACH_TIMEOUT_S, running_loop,
                            SCENE_FILE)

#: Each test runs real nodes against the wall clock: a failure is run once more (conftest).
pytestmark = pytest.mark.realtime

STALL_S = 0.5
#: How late (s) a command may reach the test's probe after mpc_node sent it. On a loaded
#: 2-core machine one command sent by the last tick before the watchdog stopped the commands
#: arrived more than 0.05 s later (one failed run of make test); 0.15 s allows for that.
DELIVERY_SLACK_S = 0.15
#: How long no command must have come after sim_node stopped before the test sends the jumped
#: state (s): the watchdog ends the commands max_tick_gap_s (0.1 s) after the last state, so
#: later ones answer the jumped state, and the node's latest plan is then older than 0.1 s.
QUIET_S = 0.3
#: The first command after the jump may differ this much (N m, any joint) from the first-knot
#: torque of the first plan from the jumped state. With the guard they are the same float64s
#: (one tick publishes both); without it the old plan's feedback came first, 50-57 Nm off
#: (4 runs; 68 Nm on joint 1 against the plan's 12 Nm).
TORQUE_TOLERANCE_NM = 1.0
#: The rate the test publishes the jumped state at (Hz; sim_node's publish_rate).
DRIVER_RATE_HZ = 250.0


def reach(tmp_path, *, sim_args=(), mpc_args=(), after_start=None, timeout=REACH_TIMEOUT_S):
    """Run sim_node and mpc_node (expert weights) until the end effector is at the goal.

    Args:
        after_start: called with the Loop once mpc_node has logged the task's start.

    Returns:
        (loop, start, reached): the Loop (its logs and probe), and the monotonic times of the
        task's start and of the first JointState at the goal.
    """
    expert = get_task('kuka', scene=str(SCENE_FILE))
    with running_loop(tmp_path, expert, sim_args=sim_args, mpc_args=mpc_args,
                      weights_on_topic=True) as loop:
        loop.wait(lambda: loop.mpc_log_has('; starting'), 'mpc_node to start the task',
                  timeout=DISCOVERY_TIMEOUT_S + 15)
        start = time.monotonic()
        if after_start is not None:
            after_start(loop)
        loop.wait(lambda: loop.ee_goal_distance(loop.probe.states[-1][1]) < GOAL_TOLERANCE_M,
                  f'the end effector within {GOAL_TOLERANCE_M * 100:g} cm of the goal',
                  timeout=timeout)
        reached = loop.probe.states[-1][0]
        # The whole motion came after the start: the stall and the timing hit the task.
        assert all(loop.ee_goal_distance(m) > 0.1 for t, m in loop.probe.states if t <= start)
        return loop, start, reached


def assert_no_collision(loop, start: float, reached: float) -> None:
    qs = positions(loop, start - 0.1, reached)
    clearance = loop.task.clearance(motion(qs))
    print(f'goal reached {reached - start:.2f} s after the start; smallest capsule-box '
          f'clearance {clearance.min() * 1e3:.1f} mm')
    assert loop.task.collisions(motion(qs)) == 0, \
        f'a capsule penetrates a box by {-clearance.min() * 1e3:.1f} mm\n{loop.logs()}'
    assert 'penetrates' not in loop.sim_log.read_text(errors='replace'), loop.logs()


def logged_between(log: str, text: str, since: float, until: float) -> list[str]:
    """Return the lines of a node's log that hold ``text`` and are stamped in [since, until].

    The stamp is the line's ROS stamp (wall clock, s since the epoch).
    """
    return [line for line in log.splitlines()
            if text in line and since <= log_stamp(line) <= until]


@pytest.mark.parametrize('stalled', ['mpc', 'sim'])
def test_a_stall_after_the_start_still_ends_without_collision(tmp_path, stalled):
    """A stall after the start still ends without collision.

    mpc_node stalls (no ticks), or sim_node does (no states, as a simulation that falls
    behind): the task clock, the arrival time of the states, waits either way; and without
    fresh states mpc_node stops commanding.

    Only the lines logged about the test's stall are checked: on a loaded machine the nodes
    stall for 0.1 s now and then by themselves, and the clock rightly waits for those too.
    """
    window = []   # monotonic start and end of the stall
    wall = []     # the same on the wall clock, which stamps the node's log

    def stall(loop):
        process = loop.mpc if stalled == 'mpc' else loop.sim
        # A few ticks into the task: three commands of it (a fixed sleep on a loaded machine
        # stopped the node before its first step, so the task's clock had not begun).
        seen = len(loop.probe.commands)
        loop.wait(lambda: len(loop.probe.commands) >= seen + 3, 'three commands of the task',
                  timeout=5.0)
        process.send_signal(signal.SIGSTOP)
        window.append(time.monotonic())
        wall.append(time.time())
        try:
            while time.monotonic() < window[0] + STALL_S:
                loop.probe.spin()  # commands are stamped as they arrive, during the stall
        finally:
            window.append(time.monotonic())
            wall.append(time.time())
            process.send_signal(signal.SIGCONT)

    loop, start, reached = reach(tmp_path, after_start=stall, timeout=REACH_TIMEOUT_S + STALL_S)
    assert_no_collision(loop, start, reached)
    log = loop.mpc_log.read_text(errors='replace')
    # The node logs the wait when it ticks again on fresh states, just after the stall; the
    # machine's own hiccups (waits below max_tick_gap_s, 0.1 s) are logged apart from it.
    waited = [line for line in logged_between(log, 'the task clock waited', wall[0],
                                              wall[1] + 1.0)
              if float(line.split('waited ')[1].split(' s')[0]) >= 0.1]
    restarted = logged_between(log, 'the task restarts from there', wall[0], wall[1] + 1.0)
    stale = logged_between(log, 's old (more than max_tick_gap_s 0.1 s): no plan and no '
                           'command', wall[0], wall[1] + 1.0)
    if stalled == 'mpc' and restarted:
        # The arm ran on under the last command and was more than restart_after_jump_rad
        # from the plan (0.24 rad once under load; 0.10 rad on a quiet machine): the task
        # restarts from there, which is as safe.
        assert len(restarted) == 1 and 'this node did not tick for' in restarted[0], log
    else:
        assert len(waited) == 1, log
        assert float(waited[0].split('waited ')[1].split(' s')[0]) > STALL_S - 0.15, waited
    if stalled == 'mpc':
        # The states came on through the node's own stall, queued: not a gap in them (every
        # such stall used to warn that they had stopped).
        assert stale == [], log
    if stalled == 'sim':
        # The watchdog: from max_tick_gap_s (0.1 s) into the gap, no command until a state
        # comes again; and afterwards commands resume. The probe stamps a command when it
        # receives it (Float64MultiArray has no header), so the window leaves
        # DELIVERY_SLACK_S for the last tick's command; without the watchdog the window
        # holds ~25 (a tick every 10 ms).
        t0, t1 = window
        during = [t for t, _ in loop.probe.commands if t0 + 0.1 + DELIVERY_SLACK_S < t < t1]
        assert during == [], f'{len(during)} commands on states older than 0.1 s'
        assert any(t > t1 for t, _ in loop.probe.commands)
        assert len(stale) == 1, log          # said once per gap, not once a tick
        assert logged_between(log, 'joint states arrive again after', wall[0],
                              wall[1] + 1.0), log


def test_with_use_sim_time_the_task_follows_a_half_speed_simulation(tmp_path):
    """With use_sim_time the task follows a half-speed simulation.

    On the wall clock the task would be over when half of it was simulated (43 sim ticks in
    contact, measured); on /clock it takes its 1 s of simulated time.
    """
    loop, start, reached = reach(
        tmp_path, sim_args=('-p', 'real_time_factor:=0.5', '-p', 'publish_clock:=true'),
        mpc_args=('-p', 'use_sim_time:=true'), timeout=2 * REACH_TIMEOUT_S)
    assert_no_collision(loop, start, reached)
    assert reached - start > 1.5  # 1 s of task at half speed, and settling


@pytest.mark.parametrize('when', ['holding', 'early'])
def test_after_a_state_gap_the_first_torque_is_from_a_plan_of_the_new_state(tmp_path, when):
    """After a state gap the first torque is from a plan of the new state.

    The robot comes back elsewhere after a gap in its joint states longer than
    max_tick_gap_s (a restarted simulation): mpc_node sends no feedback torque along its old
    plan; the first torque command is the first-knot torque of a plan from the new state.

    sim_node holds the arm at the goal, then stops; the test is then the restarted driver:
    it publishes the state sim_node starts in (the scene start, at rest) at sim_node's rate.
    Not a restarted sim_node: it publishes its scene again, and mpc_node rebuilds its
    controller when a scene arrives, before or after the first new state as discovery goes
    (1.3-2.1 s from a restarted sim_node's first state to mpc_node's first command, measured),
    so which plan the new state meets would be chance.

    when: 'holding' stops sim_node once the arm holds the goal (0.7 rad from the start);
    'early' right after the task starts, when the plan is still near the start (0.02-0.13
    rad): either way the arm, at rest at the start, restarts the task.
    """
    expert = get_task('kuka', scene=str(SCENE_FILE))
    with running_loop(tmp_path, expert, weights_on_topic=True) as loop:
        probe = loop.probe
        cue = 'holding the goal' if when == 'holding' else '; starting'
        loop.wait(lambda: loop.mpc_log_has(cue), f'mpc_node to log {cue!r}',
                  timeout=DISCOVERY_TIMEOUT_S + 15)
        loop.sim.send_signal(signal.SIGINT)
        assert loop.sim.wait(timeout=10) == 0, loop.logs()
        loop.sim = None  # stopped on purpose: Loop.wait fails when a process it watches exits
        stopped = time.monotonic()

        def quiet() -> bool:
            last = probe.commands[-1][0] if probe.commands else stopped
            return time.monotonic() - max(stopped, last) > QUIET_S

        loop.wait(quiet, f'no command for {QUIET_S:g} s after sim_node stopped',
                  timeout=DISCOVERY_TIMEOUT_S)
        names = list(probe.scene.joint_names)
        jumped = np.array(probe.scene.start_positions)
        n_commands, n_plans = len(probe.commands), len(probe.plans)

        def first_plan():
            """Return the first plan from the jumped state, or None.

            Its first knot is the state.
            """
            return next((p for p in probe.plans[n_plans:]
                         if np.abs(np.array(p.points[0].positions) - jumped).max() < 1e-9
                         and np.abs(p.points[0].velocities).max() < 1e-9), None)

        def matches(data, plan) -> bool:
            """Whether a command is the plan's first-knot torque (the same float64s)."""
            return np.abs(np.array(data) - np.array(plan.points[0].effort)).max() < 1e-9

        sent = [0.0]

        def answered() -> bool:
            # A stream, as a driver's: one state could meet a tick delayed past the watchdog.
            if time.monotonic() - sent[0] >= 1.0 / DRIVER_RATE_HZ:
                msg = JointState(name=names, position=jumped.tolist(),
                                 velocity=[0.0] * len(names))
                msg.header.stamp = probe.node.get_clock().now().to_msg()
                probe.state_pub.publish(msg)
                sent[0] = time.monotonic()
            plan = first_plan()
            return plan is not None and any(matches(c.data, plan)
                                            for _, c in probe.commands[n_commands:])

        loop.wait(answered, 'a plan from the jumped state and its torque command',
                  timeout=DISCOVERY_TIMEOUT_S)
    plan = first_plan()
    after = [np.array(c.data) for _, c in probe.commands[n_commands:]]
    before = after[:next(i for i, c in enumerate(after) if matches(c, plan))]
    u0 = np.array(plan.points[0].effort)
    off = np.abs(after[0] - u0).max()
    stale = max((np.abs(c).max() for c in before), default=0.0)
    print(f"after the jump: {len(before)} command(s) before the first plan's (up to "
          f"{stale:.1f} Nm), the first {off:.2f} Nm off that plan's first-knot torque "
          f'(up to {np.abs(u0).max():.1f} Nm)')
    # The arm came back at the start: the task restarted from there, so the plan spans the
    # whole task again, not the receding 0.5 s of the hold (a rushed motion that went 10 mm
    # into a box) or what was left of the task.
    span = plan.points[-1].time_from_start
    assert span.sec + 1e-9 * span.nanosec > 0.9 * loop.task.duration_s, plan.points[-1]
    assert 'the task restarts from there' in loop.mpc_log.read_text(errors='replace')
    assert off < TORQUE_TOLERANCE_NM, (
        f'{len(before)} torque command(s) reached the arm after the jump before the first '
        f'plan from its new state, up to {stale:.1f} Nm; the first {off:.1f} Nm off the '
        f"plan's first-knot torque: {np.round(after[0], 1).tolist()} instead of "
        f'{np.round(u0, 1).tolist()}\n{loop.logs()}')
