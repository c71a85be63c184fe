"""mpc_node as a real process over real DDS, closing the loop around a real sim_node.

One sim_node (real time, the Kuka scene config/kuka.yaml) and one mpc_node with the expert
weights from a weights file serve every test of the module: the reach, then weights on
/moirl/weights (good and bad), planned trajectory and /diagnostics, malformed JointStates,
and last Ctrl-C.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from moirl_msgs.msg import CostWeights, Demonstration, Scene
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
from moirl_ros.core.weights import save_weights_file
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from ros_helpers import DISCOVERY_TIMEOUT_S, log_stamp, process, wait_for
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

BIN = os.path.dirname(sys.executable)
SIM_NODE = os.path.join(BIN, 'sim_node')
MPC_NODE = os.path.join(BIN, 'mpc_node')
SCENE_FILE = Path(__file__).resolve().parent.parent / 'config' / 'kuka.yaml'
GOAL_TOLERANCE_M = 0.02
REACH_TIMEOUT_S = 6.0
#: How long the arm must then stay at the goal (s).
HOLD_S = 1.0
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
STREAM = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)


class Probe:
    """The test's side.

    Joint states, commands, plans, diagnostics in; weights and bad joint states out.
    """

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('mpc_test_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.states: list[tuple[float, JointState]] = []
        self.commands: list[tuple[float, Float64MultiArray]] = []
        self.plans: list[JointTrajectory] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.scene: Scene | None = None
        node = self.node
        self.state_sub = node.create_subscription(
            JointState, '/joint_states',
            lambda m: self.states.append((time.monotonic(), m)), STREAM)
        self.command_sub = node.create_subscription(
            Float64MultiArray, '/effort_controller/commands',
            lambda m: self.commands.append((time.monotonic(), m)), STREAM)
        self.plan_sub = node.create_subscription(
            JointTrajectory, '/moirl/planned_trajectory', self.plans.append, STREAM)
        self.diagnostics_sub = node.create_subscription(
            DiagnosticArray, '/diagnostics', self.diagnostics.append, 10)
        self.scene_sub = node.create_subscription(Scene, '/moirl/scene', self._on_scene, LATCHED)
        self.weights_pub = node.create_publisher(CostWeights, '/moirl/weights', LATCHED)
        self.state_pub = node.create_publisher(JointState, '/joint_states', 10)
        self.demo_pub = node.create_publisher(Demonstration, '/moirl/demonstration', LATCHED)
        self.restart = node.create_client(Trigger, '/mpc_node/restart')

    def _on_scene(self, msg: Scene) -> None:
        self.scene = msg

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Loop:
    """sim_node + mpc_node processes, their logs, the probe and the task of the scene."""

    def __init__(self, probe, sim, mpc, sim_log, mpc_log):
        self.probe, self.sim, self.mpc = probe, sim, mpc
        self.sim_log, self.mpc_log = sim_log, mpc_log
        self.task = None
        self.motion_start: float | None = None
        self.reached: float | None = None
        self.rest: np.ndarray | None = None  # joint positions before the MPC started

    def logs(self) -> str:
        return (f'--- sim_node:\n{self.sim_log.read_text(errors="replace")}\n'
                f'--- mpc_node:\n{self.mpc_log.read_text(errors="replace")}')

    def wait(self, predicate, what: str, timeout: float) -> None:
        def check():
            for name, proc in (('sim_node', self.sim), ('mpc_node', self.mpc)):
                if proc is not None and proc.poll() is not None:
                    raise AssertionError(f'{name} exited ({proc.returncode}) while waiting '
                                         f'for {what}\n{self.logs()}')
            return predicate()
        try:
            wait_for(check, timeout=timeout, what=what, spin=self.probe.spin)
        except TimeoutError as exc:
            raise AssertionError(f'{exc}\n{self.logs()}') from None

    def mpc_log_has(self, text: str) -> bool:
        return text in self.mpc_log.read_text(errors='replace')

    def ee_goal_distance(self, msg: JointState) -> float:
        q, v, _ = conversions.joint_state_arrays(msg, joint_names=self.probe.scene.joint_names)
        traj = Trajectory(xs=np.hstack([q, v])[None], us=np.zeros((0, len(q))), dt=0.01)
        return self.task.goal_distance(traj)


@pytest.fixture(scope='module')
def expert():
    """Return the Kuka task of the scene file, with its hidden expert weights."""
    return get_task('kuka', scene=str(SCENE_FILE))


@contextlib.contextmanager
def running_loop(tmp: Path, expert, *, sim_args=(), mpc_args=(), weights_on_topic=False):
    """sim_node, then mpc_node with the expert's weights, as processes, and the probe.

    Yields the Loop once mpc_node matches the test topics; the probe heard the arm at rest
    before mpc_node started, so it sees the whole motion. With ``weights_on_topic`` the
    weights come on /moirl/weights (source expert) once the topics match, instead of from a
    file: the task then starts only when the test is listening, not while it waits for
    discovery (which took seconds after another module's processes had gone).
    """
    weights_args = ()
    if not weights_on_topic:
        weights_file = tmp / 'expert_weights.yaml'
        save_weights_file(weights_file, expert.feature_names, expert.expert_weights)
        weights_args = ('-p', f'weights_file:={weights_file}')
    sim_log, mpc_log = tmp / 'sim_node.log', tmp / 'mpc_node.log'
    probe = Probe()
    try:
        with process([SIM_NODE, '--ros-args', '-p', f'scene_file:={SCENE_FILE}', *sim_args],
                     log_path=sim_log) as sim:
            lp = Loop(probe, sim, None, sim_log, mpc_log)
            lp.wait(lambda: probe.scene is not None and probe.states,
                    'sim_node to publish the scene and joint states',
                    timeout=DISCOVERY_TIMEOUT_S + 15)
            lp.task = conversions.task_from_scene_msg(probe.scene, task='kuka')
            lp.rest = np.array(probe.states[-1][1].position)
            with process([MPC_NODE, '--ros-args', *weights_args, *mpc_args],
                         log_path=mpc_log) as mpc:
                lp.mpc = mpc
                lp.wait(lambda: (probe.weights_pub.get_subscription_count() > 0
                                 and probe.state_pub.get_subscription_count() > 0
                                 and probe.command_sub.get_publisher_count() > 0),
                        'mpc_node to match the test topics', timeout=DISCOVERY_TIMEOUT_S + 15)
                if weights_on_topic:
                    probe.weights_pub.publish(conversions.weights_to_msg(
                        expert.feature_names, expert.expert_weights, iteration=0,
                        source=CostWeights.SOURCE_EXPERT))
                yield lp
    finally:
        probe.close()


@pytest.fixture(scope='module')
def loop(tmp_path_factory, expert):
    with running_loop(tmp_path_factory.mktemp('mpc'), expert) as lp:
        yield lp


def test_help_exits_0():
    done = subprocess.run([MPC_NODE, '--help'], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert 'weights_file' in done.stdout and 'rate_hz' in done.stdout


def test_parameters_are_typed_as_their_defaults():
    """An integer for a double parameter is taken (rclpy alone refuses it).

    A value of the wrong type stops the node naming the parameter.
    """
    runs = [subprocess.Popen([MPC_NODE, '--ros-args', *args], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
            for args in (('-p', 'rate_hz:=100', '-p', 'knots:=1'), ('-p', 'knots:=twenty'),
                         ('-p', 'max_tick_gap_s:=-0.5'), ('-p', 'rate_hz:=10'),
                         ('-p', 'task:=pm2'), ('-p', 'restart_after_jump_rad:=-1.0'))]
    (_, range_err), (_, type_err), (_, gap_err), (_, slow_err), (_, task_err), (_, jump_err) = [
        p.communicate(timeout=60) for p in runs]
    assert [p.returncode for p in runs] == [2] * 6, range_err + type_err + gap_err + jump_err
    assert 'parameter restart_after_jump_rad must be finite and >= 0, got -1.0' in jump_err, \
        jump_err
    assert ("mpc_node: invalid parameters: parameter task 'pm2' is a point-mass task with no "
            'robot') in task_err, task_err
    assert 'parameter knots must be >= 2, got 1' in range_err, range_err
    assert 'expecting type' not in range_err, range_err
    assert 'parameter max_tick_gap_s must be finite and >= 0, got -0.5' in gap_err, gap_err
    # At 10 Hz the default 0.1 s cap would hold back every tick.
    assert ('max_tick_gap_s 0.1 s must be 0 or at least two tick periods '
            '(2 / rate_hz = 0.2 s)') in slow_err, slow_err
    assert "parameter knots must be an integer, got 'twenty'" in type_err, type_err


def positions(loop, t0: float, t1: float) -> np.ndarray:
    """(n, nq) joint positions of the JointStates received in [t0, t1] (monotonic s)."""
    names = loop.probe.scene.joint_names
    return np.array([conversions.joint_state_arrays(m, joint_names=names).position
                     for t, m in loop.probe.states if t0 <= t <= t1])


def motion(qs: np.ndarray) -> Trajectory:
    """Return the joint positions as a Trajectory.

    For the task's kinematics; velocities unused.
    """
    return Trajectory(xs=np.hstack([qs, np.zeros_like(qs)]),
                      us=np.zeros((len(qs) - 1, qs.shape[1])), dt=1.0 / 250)


def test_expert_weights_reach_the_goal_without_collision(loop, expert):
    probe = loop.probe
    # The scene on /moirl/scene is the scene file's.
    scene = conversions.scene_from_msg(probe.scene)
    np.testing.assert_allclose(scene.goal, expert.scene.goal, rtol=0, atol=1e-12)
    assert [b.name for b in scene.boxes] == [b.name for b in expert.scene.boxes]
    # The motion starts with the first JointState off the rest position (the probe heard the
    # arm at rest before mpc_node started, so nothing of the motion is missed).

    seen = [0]

    def moved():
        for t, msg in probe.states[seen[0]:]:
            seen[0] += 1
            if np.abs(np.array(msg.position) - loop.rest).max() > 1e-3:
                loop.motion_start = t
                return True
        return False

    loop.wait(moved, 'the arm to move', timeout=30)
    assert probe.states[0][0] < loop.motion_start - 0.05  # at rest before
    distances: list[float] = []

    def reached() -> bool:
        if probe.states:
            distances.append(loop.ee_goal_distance(probe.states[-1][1]))
        return bool(distances) and distances[-1] < GOAL_TOLERANCE_M

    loop.wait(reached, f'the end effector within {GOAL_TOLERANCE_M * 100:g} cm of the goal',
              timeout=max(REACH_TIMEOUT_S - (time.monotonic() - loop.motion_start), 0.5))
    loop.reached = probe.states[-1][0]
    reached_after = loop.reached - loop.motion_start
    print(f'goal within {distances[-1] * 1e3:.1f} mm {reached_after:.2f} s after the arm '
          'started moving')
    assert reached_after <= REACH_TIMEOUT_S
    # No capsule of the arm inside a box at any received state of the motion (the task's
    # capsule-box distances, 250 Hz), and none in the simulator's own contact check.
    qs = positions(loop, loop.motion_start - 0.1, loop.reached)
    assert len(qs) > 50
    clearance = loop.task.clearance(motion(qs))
    print(f'{len(qs)} joint states, smallest capsule-box clearance {clearance.min() * 1e3:.1f} mm')
    assert loop.task.collisions(motion(qs)) == 0, \
        f'a capsule penetrates a box by {-clearance.min() * 1e3:.1f} mm'
    assert 'penetrates' not in loop.sim_log.read_text(errors='replace'), loop.logs()
    assert loop.mpc_log_has('weights from file ') and loop.mpc_log_has('.yaml applied')
    assert loop.mpc_log_has('task left: holding the goal, over a receding 0.5 s')


def test_the_arm_stays_at_the_goal(loop):
    """After the task time the plan recedes (min_horizon_s): the arm holds the goal.

    Within twice the tolerance while it settles, within it after HOLD_S, without collision.
    """
    probe = loop.probe
    if loop.reached is None:
        pytest.skip('the goal was not reached')
    loop.wait(lambda: probe.states[-1][0] >= loop.reached + HOLD_S,
              f'{HOLD_S:g} s of joint states after reaching the goal', timeout=HOLD_S + 10)
    qs = positions(loop, loop.reached, loop.reached + HOLD_S)
    ee = loop.task.ee_positions(motion(qs))
    distance = np.linalg.norm(ee - loop.task.scene.goal, axis=1)
    clearance = loop.task.clearance(motion(qs))
    print(f'holding {HOLD_S:g} s: goal distance up to {distance.max() * 1e3:.1f} mm, '
          f'clearance down to {clearance.min() * 1e3:.1f} mm')
    assert distance.max() < 2 * GOAL_TOLERANCE_M and distance[-1] < GOAL_TOLERANCE_M, \
        f'the arm leaves the goal: up to {distance.max() * 1e3:.0f} mm away, ' \
        f'{distance[-1] * 1e3:.0f} mm at the end\n{loop.logs()}'
    assert loop.task.collisions(motion(qs)) == 0
    assert 'penetrates' not in loop.sim_log.read_text(errors='replace'), loop.logs()


def test_planned_trajectory_and_diagnostics(loop):
    probe = loop.probe
    loop.wait(lambda: probe.plans, 'a planned trajectory', timeout=DISCOVERY_TIMEOUT_S)
    plan = probe.plans[-1]
    names = list(probe.scene.joint_names)
    assert list(plan.joint_names) == names
    assert len(plan.points) >= 2
    assert all(len(p.positions) == len(p.velocities) == len(p.effort) == len(names)
               for p in plan.points)
    assert plan.points[0].time_from_start.sec == plan.points[0].time_from_start.nanosec == 0
    assert all(math.isfinite(x) for p in plan.points for x in (*p.positions, *p.effort))
    # Stamped at the first knot's time, the arrival of the state it starts from: never
    # zero, never going back.
    stamps = [p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in probe.plans[-50:]]
    assert min(stamps) > 0 and all(b >= a for a, b in zip(stamps, stamps[1:]))

    def solver_values():
        for array in reversed(probe.diagnostics):
            for status in array.status:
                values = {kv.key: kv.value for kv in status.values}
                if 'mpc_node' in status.name and 'rate_hz' in values:
                    return values
        return None

    loop.wait(lambda: solver_values() is not None, '/diagnostics with solver statistics',
              timeout=DISCOVERY_TIMEOUT_S)
    values = solver_values()
    rate, median = float(values['rate_hz']), float(values['median_solve_ms'])
    print(f'/diagnostics: {rate:.1f} Hz, median solve {median:.2f} ms')
    assert rate > 0 and math.isfinite(median) and median > 0


def weights_msg(names, values, *, iteration, duration_s=0.0):
    msg = CostWeights(feature_names=list(names), values=[float(v) for v in values],
                      iteration=iteration, source=CostWeights.SOURCE_IRL,
                      duration_s=float(duration_s))
    return msg


def test_weights_are_applied_in_place_and_bad_weights_rejected(loop, expert):
    probe = loop.probe
    names, w = list(expert.feature_names), np.asarray(expert.expert_weights, float)
    # Good weights (the expert's, scaled: the same optimum) are applied without a rebuild.
    probe.weights_pub.publish(weights_msg(names, 2.0 * w, iteration=7,
                                          duration_s=expert.duration_s))
    loop.wait(lambda: loop.mpc_log_has('weights from irl iteration 7 applied'),
              'the weights of iteration 7 to be applied', timeout=DISCOVERY_TIMEOUT_S)
    # Unknown feature names, and a negative value: each rejected and logged. Their duration
    # (60 s) must not reach the planner either.
    probe.weights_pub.publish(weights_msg(names[:-1] + ['running/no_such_feature'], w,
                                          iteration=8, duration_s=60.0))
    loop.wait(lambda: loop.mpc_log_has('weights from irl iteration 8 rejected'),
              'the weights with an unknown name to be rejected', timeout=DISCOVERY_TIMEOUT_S)
    negative = w.copy()
    negative[3] = -1.0
    probe.weights_pub.publish(weights_msg(names, negative, iteration=9, duration_s=60.0))
    loop.wait(lambda: loop.mpc_log_has('CostWeights rejected'),
              'the weights with a negative value to be rejected', timeout=DISCOVERY_TIMEOUT_S)
    # An infinite duration (it used to end the node in set_dt) is rejected too.
    probe.weights_pub.publish(weights_msg(names, w, iteration=10, duration_s=math.inf))
    loop.wait(lambda: loop.mpc_log_has('duration_s must be finite and >= 0'),
              'the weights with an infinite duration to be rejected',
              timeout=DISCOVERY_TIMEOUT_S)
    # Every weight 0: any motion is optimal and the joint-limit penalty vanishes with them.
    probe.weights_pub.publish(weights_msg(names, 0.0 * w, iteration=11,
                                          duration_s=expert.duration_s))
    loop.wait(lambda: loop.mpc_log_has('CostWeights rejected: every weight is 0: there is no '
                                       'cost to plan with'),
              'the all-zero weights to be rejected', timeout=DISCOVERY_TIMEOUT_S)
    text = loop.mpc_log.read_text(errors='replace')
    assert "unknown ['running/no_such_feature']" in text, text
    assert f"missing ['{names[-1]}']" in text, text
    assert 'weights must be >= 0' in text and names[3] in text, text
    assert 'rebuil' not in text
    # The node keeps commanding and planning, over the task time of the good weights.
    n_commands, n_plans = len(probe.commands), len(probe.plans)
    loop.wait(lambda: len(probe.commands) > n_commands + 10 and len(probe.plans) > n_plans + 5,
              'commands and plans after the rejected weights', timeout=DISCOVERY_TIMEOUT_S)
    last = probe.plans[-1].points[-1].time_from_start
    span = last.sec + last.nanosec * 1e-9
    assert span < 1.0 + 1e-6, f'plan spans {span:.2f} s after the rejected weights'


def test_malformed_joint_states_are_rejected_and_the_node_keeps_running(loop):
    probe = loop.probe
    names = list(probe.scene.joint_names)
    good = probe.states[-1][1]
    position, velocity = list(good.position), list(good.velocity)
    short = JointState(name=names, position=position[:-1], velocity=velocity)
    nan = JointState(name=names, position=position[:2] + [float('nan')] + position[3:],
                     velocity=velocity)
    unknown = JointState(name=names[:-1] + ['gripper_joint'], position=position,
                         velocity=velocity)
    # The node logs at most one rejected JointState a second: publish each until its reason
    # is in the log.
    for msg, reason in ((short, f'JointState has {len(names)} names but {len(names) - 1} '
                                'position values'),
                        (nan, f"JointState position is NaN or infinite for ['{names[2]}']"),
                        (unknown, f"missing ['{names[-1]}'] (it names ['gripper_joint'] "
                                  'instead)')):
        sent = [0.0]

        def logged(msg=msg, reason=reason, sent=sent) -> bool:
            if time.monotonic() - sent[0] > 0.2:
                probe.state_pub.publish(msg)
                sent[0] = time.monotonic()
            return loop.mpc_log_has(reason)

        loop.wait(logged, f'mpc_node to log: {reason}', timeout=DISCOVERY_TIMEOUT_S)
    assert 'rejected JointState (' in loop.mpc_log.read_text(errors='replace')
    n_commands = len(probe.commands)
    loop.wait(lambda: len(probe.commands) > n_commands + 10, 'commands after the bad states',
              timeout=DISCOVERY_TIMEOUT_S)
    assert all(math.isfinite(x) for _, c in probe.commands[n_commands:] for x in c.data)


def test_all_zero_weights_before_the_scene_do_not_replace_the_good_ones(loop, expert,
                                                                        tmp_path):
    """Weights wait for the scene; all-zero ones are refused on arrival.

    So the scene applies the good weights that came before them.
    """
    probe = loop.probe
    names, w = list(expert.feature_names), np.asarray(expert.expert_weights, float)
    scene_pub = probe.node.create_publisher(Scene, '/zero/scene', LATCHED)
    weights_pub = probe.node.create_publisher(CostWeights, '/zero/weights', LATCHED)
    log = tmp_path / 'zero_mpc.log'
    argv = [MPC_NODE, '--ros-args', '-r', '__node:=zero_mpc', '-r', '/moirl/scene:=/zero/scene',
            '-r', '/moirl/weights:=/zero/weights', '-p', 'command_topic:=/zero/commands']
    with process(argv, log_path=log) as node:
        loop.wait(lambda: weights_pub.get_subscription_count() > 0
                  and scene_pub.get_subscription_count() > 0, 'the node to subscribe',
                  timeout=DISCOVERY_TIMEOUT_S)
        weights_pub.publish(weights_msg(names, w, iteration=21, duration_s=expert.duration_s))
        loop.wait(lambda: 'weights from irl iteration 21 kept until a scene arrives'
                  in log.read_text(), 'the good weights to arrive', timeout=DISCOVERY_TIMEOUT_S)
        weights_pub.publish(weights_msg(names, 0.0 * w, iteration=22, duration_s=0.5))
        loop.wait(lambda: 'CostWeights rejected: every weight is 0' in log.read_text(),
                  'the all-zero weights to be refused', timeout=DISCOVERY_TIMEOUT_S)
        scene_pub.publish(probe.scene)
        loop.wait(lambda: 'weights from irl iteration 21 applied' in log.read_text(),
                  'the scene to apply the good weights', timeout=DISCOVERY_TIMEOUT_S)
        assert node.poll() is None, log.read_text()
    text = log.read_text()
    assert f"scene 'kuka': 20 knots over {expert.duration_s:g} s" in text, text


def test_a_late_node_with_learned_weights_waits_for_their_demonstration_then_plans(
        loop, expert, tmp_path):
    """A node with learned (IRL) weights but no demonstration waits for it, then plans.

    It waits GUIDE_WAIT_S from when it could plan (scene, state and weights there) for the
    demonstration's latched copy, then plans from standing still.
    """
    from moirl_ros.nodes.mpc_node import GUIDE_WAIT_S

    probe = loop.probe
    names, w = list(expert.feature_names), np.asarray(expert.expert_weights, float)
    probe.weights_pub.publish(weights_msg(names, w, iteration=11,
                                          duration_s=expert.duration_s))
    log = tmp_path / 'late_mpc.log'
    argv = [MPC_NODE, '--ros-args', '-r', '__node:=late_mpc',
            '-p', 'command_topic:=/late/commands',            # the arm stays the first's
            '-p', 'demonstration_topic:=/late/no_demonstration']
    with process(argv, log_path=log) as late:
        def planned() -> bool:
            assert late.poll() is None, log.read_text()
            return 'task planned from standing still' in log.read_text()

        loop.wait(planned, 'the late node to plan', timeout=DISCOVERY_TIMEOUT_S + 5)
        lines = log.read_text().splitlines()

    def stamp(text: str) -> float:
        line = next(x for x in lines if text in x)
        return log_stamp(line)

    # The scene and the weights came first (the arm's state streams all the time).
    ready = max(stamp("scene 'kuka'"), stamp('weights from'))
    waited = stamp('task planned from standing still') - ready
    print(f'late node waited {waited:.2f} s for a demonstration')
    assert GUIDE_WAIT_S - 0.05 <= waited <= GUIDE_WAIT_S + 1.0, '\n'.join(lines)


def test_a_demonstration_of_the_scene_guides_the_next_plan_bad_ones_are_rejected(loop,
                                                                                 expert):
    """A demonstration of the scene guides the next plan; bad ones are rejected.

    Demonstrations on /moirl/demonstration: a malformed one is rejected and logged, one of
    another scene is kept but not used, one of this scene starts the plan after ~/restart;
    the node keeps commanding throughout.
    """
    probe = loop.probe
    names = list(probe.scene.joint_names)
    demo = expert.demonstration()
    loop.wait(lambda: probe.restart.service_is_ready() and probe.demo_pub.get_subscription_count(),
              'mpc_node ~/restart and its demonstration subscription',
              timeout=DISCOVERY_TIMEOUT_S)

    def restart():
        future = probe.restart.call_async(Trigger.Request())
        loop.wait(future.done, 'the ~/restart response', timeout=DISCOVERY_TIMEOUT_S)
        assert future.result().success, future.result().message

    bad = conversions.demonstration_to_msg(demo, scene_msg=probe.scene, joint_names=names,
                                           demo_id='demo-bad')
    bad.trajectory.points[5].positions = list(bad.trajectory.points[5].positions)[:-1]
    probe.demo_pub.publish(bad)
    loop.wait(lambda: loop.mpc_log_has('Demonstration rejected as a guide'),
              'the malformed demonstration to be rejected', timeout=DISCOVERY_TIMEOUT_S)
    reordered = conversions.demonstration_to_msg(demo, scene_msg=probe.scene,
                                                 joint_names=names[::-1], demo_id='demo-order')
    probe.demo_pub.publish(reordered)
    loop.wait(lambda: loop.mpc_log_has("demonstration 'demo-order': joints "
                                       f'{names[::-1]} are not in the order of its scene'),
              'the demonstration in another joint order to be rejected',
              timeout=DISCOVERY_TIMEOUT_S)
    # An encoder glitch (joint 1 at 5 rad from knot 50): irl_node would not learn from it.
    glitch_xs = np.array(demo.xs)
    glitch_xs[50:, 0] = 5.0
    probe.demo_pub.publish(conversions.demonstration_to_msg(
        Trajectory(xs=glitch_xs, us=demo.us, dt=demo.dt), scene_msg=probe.scene,
        joint_names=names, demo_id='demo-glitch'))
    loop.wait(lambda: loop.mpc_log_has('Demonstration rejected as a guide: demonstration '
                                       'leaves the joint limits by more than 0.05 rad'),
              'the demonstration beyond the joint limits to be rejected',
              timeout=DISCOVERY_TIMEOUT_S)
    other = conversions.scene_from_msg(probe.scene)
    other_msg = conversions.scene_to_msg(dataclasses.replace(other, goal=other.goal + 0.1))
    probe.demo_pub.publish(conversions.demonstration_to_msg(
        demo, scene_msg=other_msg, joint_names=names, demo_id='demo-elsewhere'))
    loop.wait(lambda: loop.mpc_log_has("demonstration 'demo-elsewhere'"),
              "the other scene's demonstration to arrive", timeout=DISCOVERY_TIMEOUT_S)
    restart()
    loop.wait(lambda: loop.mpc_log_has("demonstration 'demo-elsewhere' is of another scene: "
                                       'planning from standing still'),
              'a plan from standing still', timeout=DISCOVERY_TIMEOUT_S)
    probe.demo_pub.publish(conversions.demonstration_to_msg(
        demo, scene_msg=probe.scene, joint_names=names, demo_id='demo-here'))
    loop.wait(lambda: loop.mpc_log_has("demonstration 'demo-here'"),
              "the scene's demonstration to arrive", timeout=DISCOVERY_TIMEOUT_S)
    restart()
    loop.wait(lambda: loop.mpc_log_has("task planned from demonstration 'demo-here'"),
              'a plan from the demonstration', timeout=DISCOVERY_TIMEOUT_S)
    n_commands = len(probe.commands)
    loop.wait(lambda: len(probe.commands) > n_commands + 10, 'commands after the guided plan',
              timeout=DISCOVERY_TIMEOUT_S)
    assert all(math.isfinite(x) for _, c in probe.commands[n_commands:] for x in c.data)


def test_ctrl_c_exits_0(loop):
    loop.mpc.send_signal(signal.SIGINT)
    assert loop.mpc.wait(timeout=10) == 0, loop.logs()
    loop.sim.send_signal(signal.SIGINT)
    assert loop.sim.wait(timeout=10) == 0, loop.logs()
