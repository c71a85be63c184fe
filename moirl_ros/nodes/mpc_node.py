"""mpc_node: model-predictive control with the current cost weights.

Solves the task's feature-based OC problem (the one the IRL learns on: same features, same
duration, same terminal time; see moirl_ros.core.mpc) from the measured joint state at
``rate_hz``, in ``knots`` knots over the time left of the task (shrinking horizon, then
receding with ``min_horizon_s``), warm-started from the previous plan; between solves every
JointState gets the feedback torque u(t) - K(t) (x - x(t)) along the latest plan. The task clock
is the arrival time, on the node's clock (simulated time under ``use_sim_time``), of the state
each plan starts from; it starts at the first solve (when scene, state and weights are there),
advances at most ``max_tick_gap_s`` per tick (a stalled node or state stream pauses the task),
and ``~/restart`` starts it again. New weights on
``/moirl/weights`` are applied in place (no rebuild). The first plan of each task starts from
the latest demonstration of the same scene (``guide_with_demonstration``): the learned cost
decides the plan, the demonstration which way round the obstacles the solver looks first.
Publishes torques on
``/effort_controller/commands`` (std_msgs/Float64MultiArray) and the plan on
``/moirl/planned_trajectory`` (trajectory_msgs/JointTrajectory). ``~/enable``
(std_srvs/SetBool) hands the arm over (no commands, no plans) and takes it back (the task
restarts from the current state); ``~/active_weights`` echoes the weights acted on, stamped
when the first command from a plan solved with them went out.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from moirl_msgs.msg import CostWeights, Demonstration, Scene
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.errors import InvalidDemonstrationError, InvalidOptionsError, MoirlError
from moirl_ros.core.mpc import check_plannable, ModelPredictiveController
from moirl_ros.core.tasks import check_arm_task
from moirl_ros.core.weights import load_weights_file
from moirl_ros.nodes.parameters import (check_parameter, check_topic_parameter,
                                        check_topic_types, declare_parameters)
from moirl_ros.nodes.qos import LATCHED
from moirl_ros.nodes.rejections import RejectionLog
from moirl_ros.nodes.runner import run_node
import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

#: Learned weights imply a demonstration: how long a late joiner waits for its latched copy
#: before it plans from standing still (s). Discovering its publisher, another process, took
#: up to 1.35 s in make demo.
GUIDE_WAIT_S = 3.0
#: Sensor and command streams: the newest sample is what matters.
STREAM = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE)


#: name -> (default, description); declared read-only (moirl_ros.nodes.parameters).
PARAMETERS = {
    'task': ('kuka', 'arm task whose features define the cost (kuka, kuka_changed; its scene '
                     'comes on /moirl/scene)'),
    'knots': (20, 'knots of the problem over the time left of the task'),
    'duration_s': (0.0, "task duration; 0 = the task's T dt (the learned weights then keep "
                        'their meaning, see docs/design/mpc_plan.md)'),
    'min_horizon_s': (0.2, 'shortest span of the plan; after the task time it recedes with it'),
    'hold_horizon_s': (0.5, 'span once less than min_horizon_s of the task is left; it then '
                            'recedes with it (longer is steadier at the goal, see '
                            'docs/design/mpc_plan.md)'),
    'hold_terminal_cost': (True, 'after the task time, also pay the terminal terms as a rate '
                                 '(w_T / hold_horizon_s on their running twins): the arm holds '
                                 'the goal instead of settling where the running terms balance'),
    'rate_hz': (100.0, 'control rate: one plan per tick (a torque command goes out per tick '
                       'and per joint state: feedback along the latest plan)'),
    'max_tick_gap_s': (0.1, 'the most the task clock (the arrival time of the states the '
                            'plans start from) advances from one tick to the next: when the '
                            'node or the state stream stalls the task waits instead of '
                            'rushing the rest of the motion; and the oldest state a plan '
                            'starts from: no command on an older one. 0 = no limit, else at '
                            'least two tick periods'),
    'restart_after_jump_rad': (0.2, 'when the joint states come again after more than '
                                    'max_tick_gap_s without (or this node did not tick for '
                                    'that long), and a joint is farther than this '
                                    "from the latest plan, or the arm is at rest at the task's "
                                    'start (a restarted robot, one moved by hand), the task '
                                    'restarts from there; 0 = never'),
    'sqp_iterations': (1, 'SQP iterations per plan (1 = real-time iteration)'),
    'weights_file': ('', "YAML {feature name: weight}; '' waits for /moirl/weights"),
    'listen_weights': (True, 'apply weights from /moirl/weights (false for the expert '
                             'teacher; needs a weights_file then)'),
    'guide_with_demonstration': (True, 'start the first plan of a task from the latest '
                                       'demonstration of the same scene instead of standing '
                                       'still (the taught way round the obstacles; see '
                                       'docs/design/mpc_plan.md)'),
    'demonstration_topic': ('/moirl/demonstration', 'moirl_msgs/Demonstration topic of the '
                                                    'guide'),
    'joint_states_topic': ('/joint_states', 'sensor_msgs/JointState topic of the robot state'),
    'command_topic': ('/effort_controller/commands', 'std_msgs/Float64MultiArray joint torque '
                                                     'commands'),
    'enabled': (True, 'command the arm from the start; false waits for ~/enable (the arm is '
                      "another controller's until then)"),
}


#: An arm within these of the task's start state (largest joint) is at rest there.
AT_START_RAD = 0.005
AT_REST_RAD_S = 0.01


class MpcNode(Node):
    """Model-predictive controller of the scene's robot."""

    def __init__(self) -> None:
        super().__init__('mpc_node')
        p = declare_parameters(self, PARAMETERS)
        self._task_name = p['task']
        check_arm_task(self._task_name, what='parameter task')
        self._knots = p['knots']
        self._duration = p['duration_s']
        self._min_horizon = p['min_horizon_s']
        self._hold_horizon = p['hold_horizon_s']
        self._hold_terminal_cost = p['hold_terminal_cost']
        self._rate = p['rate_hz']
        self._sqp_iterations = p['sqp_iterations']
        self._max_tick_gap = p['max_tick_gap_s']
        self._jump_rad = p['restart_after_jump_rad']
        for name, ok, requirement in (
                ('knots', self._knots >= 2, '>= 2'),
                ('duration_s', math.isfinite(self._duration) and self._duration >= 0,
                 'finite and >= 0'),
                ('min_horizon_s', math.isfinite(self._min_horizon) and self._min_horizon > 0,
                 'finite and > 0'),
                ('hold_horizon_s',
                 math.isfinite(self._hold_horizon) and self._hold_horizon > 0,
                 'finite and > 0'),
                ('rate_hz', math.isfinite(self._rate) and self._rate > 0, 'finite and > 0'),
                ('sqp_iterations', self._sqp_iterations >= 1, '>= 1'),
                ('max_tick_gap_s',
                 math.isfinite(self._max_tick_gap) and self._max_tick_gap >= 0,
                 'finite and >= 0'),
                ('restart_after_jump_rad', math.isfinite(self._jump_rad) and self._jump_rad >= 0,
                 'finite and >= 0')):
            check_parameter(name, p[name], ok, requirement)
        for name in ('command_topic', 'joint_states_topic', 'demonstration_topic'):
            check_topic_parameter(name, p[name])
        topics = {'command_topic': (p['command_topic'], Float64MultiArray),
                  'joint_states_topic': (p['joint_states_topic'], JointState)}
        if p['guide_with_demonstration']:
            topics['demonstration_topic'] = (p['demonstration_topic'], Demonstration)
        check_topic_types(self, topics, {
            '/moirl/planned_trajectory': JointTrajectory, '/moirl/scene': Scene,
            '/diagnostics': DiagnosticArray,
            **({'/moirl/weights': CostWeights} if p['listen_weights'] else {})})
        if 0 < self._max_tick_gap < 2.0 / self._rate:
            # Else every on-time tick would count as a stall and the task would run slow.
            raise InvalidOptionsError(
                f'mpc_node: max_tick_gap_s {self._max_tick_gap:g} s must be 0 or at least two '
                f'tick periods (2 / rate_hz = {2.0 / self._rate:g} s)')
        weights_file = p['weights_file']
        if not (weights_file or p['listen_weights']):
            raise InvalidOptionsError(
                'parameter listen_weights is false and weights_file is empty: mpc_node would '
                'have no cost to plan with; give weights_file:=FILE or leave listen_weights '
                'true', option='listen_weights', requirement='true without a weights_file',
                value=False)
        self._weights = load_weights_file(weights_file) if weights_file else None
        # How the log names the weights held (applied again to each new scene's problem).
        self._weights_source = f'file {weights_file}'
        # The CostWeights of the weights held, echoed on ~/active_weights once a command
        # from a plan solved with them goes out (pending until then), and the one echoed.
        self._weights_msg: CostWeights | None = None if self._weights is None else \
            conversions.weights_to_msg(list(self._weights), list(self._weights.values()),
                                       iteration=0, source=CostWeights.SOURCE_FILE)
        self._echo_pending: CostWeights | None = None
        self._echoed: CostWeights | None = None
        self._enabled = p['enabled']

        self._controller: ModelPredictiveController | None = None
        self._weights_duration = 0.0  # duration_s of the latest weights: each scene's problem
        self._plan_time: float | None = None  # node-clock time of the latest plan's first knot
        self._joint_names: list[str] = []
        self._rejections = RejectionLog(self.get_logger().error, what='JointState',
                                        period_s=1.0)
        self._scene = None                    # SceneSpec of the current scene
        self._guide: tuple[str, Trajectory, object] | None = None  # (id, motion, SceneSpec)
        self._guiding = p['guide_with_demonstration']
        self._learned_weights = False          # weights from IRL came: a demonstration exists
        self._ready_at: float | None = None    # when the node could first plan this task
        self._x: np.ndarray | None = None
        self._x_stamp = None  # node-clock Time the latest state arrived: the task's time
        self._stale_since: float | None = None  # arrival of the state the watchdog found old
        self._stale_said = -math.inf             # when it last said so
        self._last_tick_s: float | None = None  # node-clock time of the previous tick
        self._deferred = False   # the previous tick, late, left an old state for this one
        self._own_stall = False  # the open gap (_stale_since) is this node's: states queued
        self._tick_x_time: float | None = None  # arrival of the state the last tick saw
        self._task_start: np.ndarray | None = None  # (nq,) where the running task started
        self._solve_ms: list[float] = []
        self._ticks = 0
        self._command_pub = self.create_publisher(
            Float64MultiArray, p['command_topic'], STREAM)
        self._plan_pub = self.create_publisher(JointTrajectory, '/moirl/planned_trajectory',
                                               STREAM)
        self.create_subscription(Scene, '/moirl/scene', self._on_scene, LATCHED)
        self.create_subscription(JointState, p['joint_states_topic'],
                                 self._on_joint_state, STREAM)
        if p['listen_weights']:
            self.create_subscription(CostWeights, '/moirl/weights', self._on_weights, LATCHED)
        if self._guiding:
            # Depth 1 of a transient_local topic: a late joiner gets the latest demonstration.
            self.create_subscription(Demonstration,
                                     p['demonstration_topic'],
                                     self._on_demonstration, LATCHED)
        self.create_service(Trigger, '~/restart', self._on_restart)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self._active_pub = self.create_publisher(CostWeights, '~/active_weights', LATCHED)
        self.create_timer(1.0 / self._rate, self._on_tick)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._report_period = 1.0
        self._last_report = time.monotonic()
        self.create_timer(self._report_period, self._report)
        sources = ([f'weights file {weights_file}'] if weights_file else []) + (
            ['weights on /moirl/weights'] if p['listen_weights'] else [])
        self.get_logger().info(
            f'task {self._task_name!r}: waiting for a scene on /moirl/scene and joint states '
            f"on {p['joint_states_topic']}; {' and '.join(sources)}; "
            f"commands on {p['command_topic']} at {self._rate:g} Hz"
            + ('' if self._enabled else ' once ~/enable is called (enabled false)'))

    def _on_scene(self, msg: Scene) -> None:
        try:
            task = conversions.task_from_scene_msg(msg, task=self._task_name)
            scene = conversions.scene_from_msg(msg)
            duration = self._duration or self._weights_duration or task.duration_s
            ocp = task.make_ocp(x0=task.x0, horizon=self._knots, dt=duration / self._knots)
            controller = ModelPredictiveController(
                ocp, duration_s=duration, min_horizon_s=min(self._min_horizon, duration),
                hold_horizon_s=self._hold_horizon, hold_terminal_cost=self._hold_terminal_cost,
                sqp_iterations=self._sqp_iterations,
                max_tick_gap_s=self._max_tick_gap or None)
        except (MoirlError, ValueError) as exc:
            self.get_logger().error(f'scene rejected: {exc}')
            return
        self._controller = controller
        self._task_restarted()
        self._joint_names = list(msg.joint_names)
        self._scene = scene
        self.get_logger().info(
            f'scene {msg.name!r}: {ocp.horizon} knots over {duration:g} s, {ocp.n_features} '
            f'features, {self._rate:g} Hz')
        if self._weights is not None and not self._apply(self._weights, self._weights_source,
                                                         self._weights_msg):
            self._weights = None  # never plan with the problem's neutral weights instead

    def _on_restart(self, request, response):
        response.success = self._controller is not None
        if self._controller is not None:
            self._controller.restart()
            self._task_restarted()
            self._ready_at = None
        response.message = 'task clock restarted' if response.success else 'no scene yet'
        return response

    def _on_enable(self, request, response):
        response.success = True
        if request.data == self._enabled:
            response.message = f"already {'enabled' if self._enabled else 'disabled'}"
            return response
        self._enabled = request.data
        if not self._enabled:
            response.message = 'disabled: no commands and no plans until ~/enable true'
        else:
            # The arm comes back from wherever it was taken: a fresh task from there, as
            # ~/restart; the tick and state gaps of the handed-over time are no stall.
            if self._controller is not None:
                self._controller.restart()
                self._task_restarted()
            self._ready_at = None
            self._last_tick_s = self._tick_x_time = self._stale_since = None
            self._deferred = self._own_stall = False
            missing = [what for what, there in (('a scene', self._controller is not None),
                                                ('joint states', self._x is not None),
                                                ('weights', self._weights is not None))
                       if not there]
            response.message = ('enabled: the task restarts from the current state with the '
                                'current weights'
                                + (f" once {' and '.join(missing)} arrive" if missing else ''))
        self.get_logger().info(f'~/enable: {response.message}')
        return response

    def _task_restarted(self) -> None:
        """Forget the timing of the task before (a restart, a new scene's controller)."""
        self._plan_time = None
        self._task_start = None
        self._solve_ms.clear()  # the rate window restarts with the task clock
        self._ticks = 0

    def _apply(self, weights: dict[str, float], source: str,
               msg: CostWeights | None) -> bool:
        try:
            self._controller.set_weights(self._controller.ocp.weights_from_dict(weights))
        except MoirlError as exc:
            self.get_logger().error(f'weights from {source} rejected: {exc}')
            return False
        self._weights, self._weights_source, self._weights_msg = weights, source, msg
        # Echoed with the next command (a plan solved from now on has them); the same ones
        # applied to a new scene's problem are not new.
        self._echo_pending = None if msg is self._echoed else msg
        self.get_logger().info(f'weights from {source} applied')
        return True

    def _on_weights(self, msg: CostWeights) -> None:
        try:
            weights = conversions.weights_from_msg(msg)
            # Now, not only when applied: weights that wait for the scene replace good ones.
            check_plannable(list(weights.values()))
        except MoirlError as exc:
            self.get_logger().error(f'CostWeights rejected: {exc}')
            return
        self._learned_weights |= msg.source == CostWeights.SOURCE_IRL
        source = f'{msg.source or "an unnamed source"} iteration {msg.iteration}'
        if self._controller is None:
            self._weights = weights  # applied when the scene arrives
            self._weights_source = source
            self._weights_msg = msg
            self._weights_duration = msg.duration_s
            self.get_logger().info(f'weights from {source} kept until a scene arrives')
            return
        if not self._apply(weights, source, msg):
            return  # rejected weights change nothing, not even the planned duration
        self._weights_duration = msg.duration_s  # also for the problems of later scenes
        if not self._duration and msg.duration_s > 0:
            # Plan over the time the weights were learned for (see moirl_ros.core.mpc).
            if msg.duration_s != self._controller.duration_s:
                self.get_logger().info(f"task duration {msg.duration_s:g} s, the weights' "
                                       f'(was {self._controller.duration_s:g} s)')
            self._controller.duration_s = msg.duration_s
            self._controller.min_horizon_s = min(self._min_horizon, msg.duration_s)

    def _on_demonstration(self, msg: Demonstration) -> None:
        try:
            trajectory, _, scene_msg = conversions.demonstration_from_msg(msg)
            scene = conversions.scene_from_msg(scene_msg)
            # What irl_node would not learn from (beyond the joint limits, a glitch) does not
            # guide a plan either.
            conversions.task_from_scene_msg(scene_msg, task=self._task_name).check_demonstration(
                trajectory, any_horizon=True)
        except MoirlError as exc:
            self.get_logger().error(f'Demonstration rejected as a guide: {exc}')
            return
        self._guide = (msg.id, trajectory, scene)
        self.get_logger().info(f'demonstration {msg.id!r} ({trajectory.horizon + 1} knots) will '
                               'guide the next task plan of its scene')

    def _waiting_for_guide(self) -> bool:
        """Learned weights imply a demonstration: give a late joiner time to send it.

        A late joiner gives its latched copy (from another publisher, discovered on its own
        time) GUIDE_WAIT_S from when it could plan.
        """
        if not (self._guiding and self._guide is None and self._learned_weights):
            return False
        now = time.monotonic()
        if self._ready_at is None:
            self._ready_at = now
            self.get_logger().info(f'learned weights but no demonstration yet: waiting up to '
                                   f'{GUIDE_WAIT_S:g} s for it to guide the first plan')
        return now - self._ready_at < GUIDE_WAIT_S

    def _usable_guide(self) -> Trajectory | None:
        """Return the latest demonstration if it was made in the current scene, else None."""
        if self._guide is None:
            return None
        demo_id, trajectory, scene = self._guide
        if not conversions.scenes_equal(scene, self._scene, atol=1e-6):
            self.get_logger().info(f'demonstration {demo_id!r} is of another scene: planning '
                                   'from standing still')
            return None
        return trajectory

    def _on_joint_state(self, msg: JointState) -> None:
        if not self._joint_names:
            return
        try:
            q, v, _ = conversions.joint_state_arrays(msg, joint_names=self._joint_names)
        except MoirlError as exc:
            self._rejections.reject(str(exc))
            return
        self._x = np.concatenate([q, v])
        self._x_stamp = self.get_clock().now()
        last = self._controller.last if self._controller is not None else None
        if self._stale_since is not None:
            self._on_states_resumed(last)
            last = self._controller.last
        if (self._enabled and last is not None and self._weights is not None
                and self._plan_time is not None):
            elapsed = self._x_time() - self._plan_time
            if elapsed < 0 or (self._max_tick_gap and elapsed > self._max_tick_gap):
                # A plan that old was made for another moment (a restarted robot, a stall),
                # one from later for another clock (reset simulated time): its feedback gains
                # on this state gave 68 Nm to a robot back at its start (test_nodes_mpc_clock).
                # The next tick plans from this state.
                return
            self._publish_torque(last.torque(self._x, elapsed))

    def _open_gap(self, since: float, *, own: bool) -> None:
        """Open a gap, unless one is open.

        ``since`` is the arrival of the last state before it; ``own`` says this node's ticks
        stalled, not (yet known to be) the states.
        """
        if self._stale_since is None:
            self._stale_since = since
            self._stale_said = -math.inf
            self._own_stall = own

    def _on_states_resumed(self, last) -> None:
        """Handle the first joint state after a gap.

        A gap: the watchdog found the latest one too old, or this node did not tick for longer
        than max_tick_gap_s. Restart the task if the arm is not where the latest plan has it.
        """
        before, self._stale_since = self._stale_since, None
        gap = self._x_time() - before
        what = (f'this node did not tick for {gap:.3f} s' if self._own_stall
                else f'joint states arrive again after {gap:.3f} s without')
        self._own_stall = False
        if last is None or self._plan_time is None or self._task_start is None:
            # A new scene or a restart came first: the task starts from this state anyway.
            self.get_logger().info(f'{what}; the task starts from the latest')
            return
        # Against where the plan had the arm at the last state before the gap: a robot held
        # by its driver through the gap (a stalled simulation) is still about there.
        moved = last.position_error(self._x, max(before - self._plan_time, 0.0))
        # Early in a task the plan is still near the start, so a robot restarted there is
        # within the threshold (0.02-0.13 rad 0.05-0.25 s in), while the task's time went on
        # without it: the rushed rest touched the pillar (up to 189 sim ticks). An arm at rest
        # at the task's start is such a robot. (A stall before the motion began leaves it
        # there too: a restart then loses nothing. A stalled simulation keeps its speed.)
        nq = self._task_start.size
        back = float(np.max(np.abs(self._x[:nq] - self._task_start)))
        speed = float(np.max(np.abs(self._x[nq:])))
        why = None
        if self._jump_rad and moved > self._jump_rad:
            why = (f'the arm {moved:.2f} rad from the plan (more than restart_after_jump_rad '
                   f'{self._jump_rad:g})')
        elif self._jump_rad and back <= AT_START_RAD and speed <= AT_REST_RAD_S:
            why = (f"the arm at rest at the task's start ({back:.4f} rad from it, "
                   f'{moved:.3f} rad from the plan)')
        if why is not None:
            # Going on would plan the rest of the task (or the short hold) from elsewhere: a
            # rushed motion through the boxes the whole task goes round (seen: 10 mm deep).
            self._controller.restart()
            self._task_restarted()
            self.get_logger().warning(f'{what}, {why}: the task restarts from there')
        else:
            self.get_logger().info(f'{what}, the arm {moved:.3f} rad from the plan ({back:.3f} '
                                   f"rad and {speed:.3f} rad/s from rest at the task's "
                                   'start): planning from there')

    def _on_tick(self) -> None:
        if (not self._enabled or self._controller is None or self._x is None
                or self._weights is None):
            return
        now_s = self._clock_s()
        age = now_s - self._x_time()
        late = self._last_tick_s is not None and now_s - self._last_tick_s > self._max_tick_gap
        self._last_tick_s = now_s
        if (self._max_tick_gap and late and age <= self._max_tick_gap
                and self._stale_since is None and self._tick_x_time is not None
                and self._x_time() - self._tick_x_time > self._max_tick_gap):
            # This node stalled inside a tick (a publish blocked 0.3 s on shared memory), and
            # a state taken right after came in fresh: no gap was open, yet the arm may be
            # far from the plan. The same check as after a gap, from the last tick's state.
            self._open_gap(self._tick_x_time, own=True)
            self._on_states_resumed(self._controller.last)
        self._tick_x_time = self._x_time()
        if self._max_tick_gap and age > self._max_tick_gap and late and not self._deferred:
            # This node stalled: the states may have come on, waiting in the subscription's
            # queue, which the executor takes after this tick (before it waits again). So no
            # warning that they stopped (before, every stall of this node said so). The arm
            # is still checked against the plan when the next state is taken, as after a gap
            # in the states: the robot may have moved, or restarted, meanwhile.
            self._deferred = True
            self._open_gap(self._x_time(), own=True)
            return
        self._deferred = False
        if self._max_tick_gap and age > self._max_tick_gap:
            # A watchdog: torques planned from a stale state are open loop for a robot that
            # may still move; without commands the driver's own timeout holds it (sim_node).
            # Said once per gap, then every 10 s while it lasts (a robot restarting takes
            # seconds), and the end of the gap is logged.
            self._open_gap(self._x_time(), own=False)
            self._own_stall = False  # the next tick still had no new state: they stopped
            if self._clock_s() - self._stale_said >= 10.0:
                self._stale_said = self._clock_s()
                self.get_logger().warning(
                    f'the latest joint state is {age:.3f} s old (more than max_tick_gap_s '
                    f'{self._max_tick_gap:g} s): no plan and no command until a new one '
                    'arrives')
            return
        try:
            if self._controller.last is None:
                if self._waiting_for_guide():
                    return
                # First solve, outside the task clock; the next tick starts the task.
                guide = self._usable_guide()
                try:
                    step = self._controller.prepare(self._x, guide=guide)
                except InvalidDemonstrationError as exc:
                    self.get_logger().error(f'demonstration {self._guide[0]!r} dropped as a '
                                            f'guide: {exc}')
                    self._guide = None
                    return
                self._task_start = self._x[:self._x.size // 2].copy()
                start = (f'from demonstration {self._guide[0]!r}' if guide is not None
                         else 'from standing still')
                self.get_logger().info(f'task planned {start} in {step.solve_time_s:.2f} s '
                                       f'({step.iterations} SQP iterations); starting')
                self._last_report = max(self._last_report, time.monotonic())  # rate from here
                return
            # The task runs on the arrival of states, not on the ticks: when the robot's
            # state stops coming (a simulation that falls behind, a sensor gap) it waits too.
            now = self._x_time()
            waited_before = self._controller.clock_wait_s
            was_holding = self._controller.holding
            step = self._controller.step(self._x, now_s=now)
            self._plan_time = now
            if self._controller.holding and not was_holding:
                # The teacher's cue: the motion is over (e.g. Ctrl-C the expert in the README's
                # loop once demo_recorder has published).
                self.get_logger().info(
                    f'less than min_horizon_s {self._controller.min_horizon_s:g} s of the '
                    f'{self._controller.duration_s:g} s task left: holding the goal, over a '
                    f'receding {self._hold_horizon:g} s')
            waited = self._controller.clock_wait_s - waited_before
            if waited > 0:
                text = (f'{waited + self._max_tick_gap:.3f} s between the states of two ticks '
                        f'(this node or the state stream stalled): the task clock waited '
                        f'{waited:.3f} s ({self._controller.clock_wait_s:.3f} s in this task)')
                if waited >= self._max_tick_gap:
                    # A stall: always said (a hiccup's line just before must not hide it).
                    self.get_logger().warning(text)
                else:
                    self.get_logger().warning(text, throttle_duration_sec=1.0)
        except MoirlError as exc:
            self.get_logger().error(f'MPC solve failed: {exc}', throttle_duration_sec=1.0)
            return
        self._solve_ms.append(step.solve_time_s * 1e3)
        self._ticks += 1
        if self._publish_torque(step.plan.us[0]) and self._echo_pending is not None:
            # The first command from a plan solved with the weights applied last.
            self._echo(self._echo_pending)
        self._plan_pub.publish(conversions.plan_to_msg(  # stamped at its first knot's time
            step.plan, joint_names=self._joint_names, stamp=self._x_stamp.to_msg()))

    def _echo(self, msg: CostWeights) -> None:
        """Publish the weights acted on, on ~/active_weights, stamped now."""
        self._active_pub.publish(conversions.weights_to_msg(
            msg.feature_names, msg.values, iteration=msg.iteration, source=msg.source,
            stamp=self.get_clock().now().to_msg(), duration_s=msg.duration_s,
            version=msg.version, demonstration_id=msg.demonstration_id))
        self._echoed, self._echo_pending = msg, None

    def _clock_s(self) -> float:
        """Return the node's clock (s): the task runs on simulated time under use_sim_time."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _x_time(self) -> float:
        """When the latest state arrived, on the node's clock (s)."""
        return self._x_stamp.nanoseconds * 1e-9

    def _publish_torque(self, tau: np.ndarray) -> bool:
        """Publish a torque command; False if none may go out now."""
        if not self.context.ok():
            return False  # Ctrl-C arrived while a callback ran: nothing may be published now
        self._command_pub.publish(Float64MultiArray(data=[float(t) for t in tau]))
        return True

    def _report(self) -> None:
        """Solve statistics of the last period on /diagnostics (the ROS convention)."""
        status = DiagnosticStatus(name=f'{self.get_name()}: solver', hardware_id='mpc')
        now = time.monotonic()
        elapsed, self._last_report = now - self._last_report, now
        if self._solve_ms:
            median = statistics.median(self._solve_ms)
            rate = self._ticks / elapsed  # over the time that passed, not the nominal period
            status.level = DiagnosticStatus.OK if median <= 1e3 / self._rate else \
                DiagnosticStatus.WARN
            status.message = f'{rate:.0f} Hz, median {median:.1f} ms'
            status.values = [
                KeyValue(key='solves', value=str(self._ticks)),
                KeyValue(key='rate_hz', value=f'{rate:.3f}'),
                KeyValue(key='median_solve_ms', value=f'{median:.4f}'),
                KeyValue(key='max_solve_ms', value=f'{max(self._solve_ms):.4f}')]
            self._solve_ms.clear()
            self._ticks = 0
        elif not self._enabled:
            status.level = DiagnosticStatus.OK
            status.message = 'disabled: the arm is handed over (~/enable true takes it back)'
        else:
            status.level = DiagnosticStatus.WARN
            status.message = 'waiting for ' + ('scene' if self._controller is None else
                                               'joint states' if self._x is None else 'weights')
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; returns the exit status (2 for invalid parameters)."""
    parser = argparse.ArgumentParser(
        prog='mpc_node', description='Model-predictive OC with the current cost weights. '
        f'Parameters (ROS, read at start): {", ".join(PARAMETERS)}; pass them with '
        '--ros-args -p NAME:=VALUE or --params-file FILE.')
    return run_node(MpcNode, parser, argv)


if __name__ == '__main__':
    sys.exit(main())
