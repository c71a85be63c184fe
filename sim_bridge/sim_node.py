"""sim_node: MuJoCo simulation of the torque-controlled arm, its obstacle boxes and goal.

Topics:
  sub ``/effort_controller/commands`` std_msgs/Float64MultiArray: joint torques (N m) in the
      scene's joint order (the ros2_control effort-controller convention: raw torques, no
      gravity compensation added). Reliable, depth 10.
  pub ``/joint_states`` sensor_msgs/JointState: position, velocity and applied (clamped)
      effort at ``publish_rate``. Reliable, depth 10.
  pub ``/moirl/scene`` moirl_msgs/Scene: once, reliable, transient_local, depth 1.
  pub ``/clock`` rosgraph_msgs/Clock: only with ``publish_clock``.
  sub ``~/scene`` moirl_msgs/Scene: a new scene to simulate (a page dragging the goal and the
      boxes). Reliable, volatile, depth 1. Checked as ``scene_file`` is, and refused (one
      logged error naming the problem, the current scene kept) for another robot, frame or
      joint names, or a box that would intersect the arm where it is now. Boxes that only
      move are moved; any other change of the box set rebuilds the MuJoCo model, the arm's
      state (q, v, command, hold) kept. The start stays the scene's unless the message sets
      ``start_positions``. An accepted scene is published again on ``/moirl/scene`` with a
      new stamp.

Services:
  ``~/reset`` std_srvs/Trigger: the arm back at rest at the scene's start configuration,
      held (gravity-compensated hold) until the next command. In lockstep the reset state is
      published once at once.

Timing. In real-time mode a wall-clock timer at ``publish_rate`` advances MuJoCo in one batch
to ``real_time_factor`` x the wall time elapsed (no 1 kHz ROS timer: a batch is one C call).
JointStates are due every ``real_time_factor / publish_rate`` s of simulated time (so
``publish_rate`` per wall s) and are published with the state of their own step: a tick that
comes late (a loaded machine) publishes the samples it owes instead of losing them. A
command first brings the physics up to its arrival time with the previous torque, then takes
over, so commands act at their arrival time, not at the next tick. When the node falls more
than ``MAX_LAG_S`` of wall time behind, it drops the backlog (the simulation slows down
rather than bursting) and warns.

Lockstep mode (``lockstep: true``, deterministic tests and stepping controllers): physics
advances only when a command arrives, by exactly ``lockstep_period`` (a whole number of
physics steps), and one JointState is published after each command. The state after k
commands depends only on the commands, never on wall time or machine load. Until the first
command arrives the start state is republished at ``publish_rate`` (same stamp) so a late
controller finds it; after that there is exactly one JointState per command. A rejected
command still advances one period with the last good command held, so a controller
waiting for the next state never stalls. ``command_timeout`` does not apply (without commands
the physics does not move).

Stamps are simulated time anchored at the ROS time the node started, i.e. start time +
k x timestep: at real_time_factor 1 they track the wall clock, in lockstep or at other factors
they stay exactly evenly spaced.

Bad commands (wrong length, NaN/inf) are rejected and logged (at most once a second per kind
of fault, with a running count), the last good command stays in force. Without a good
command for ``command_timeout`` s the arm holds the position it has then with gravity compensation
(computed-torque PD + bias forces, :meth:`sim_bridge.mujoco_sim.MujocoSim.hold`); a new good
command resumes torque control.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from moirl_msgs.msg import Scene as SceneMsg
from moirl_ros.conversions import scene_from_msg, scene_to_msg, SceneSpec, task_from_scene_msg
from moirl_ros.core.errors import InvalidCommandError, InvalidOptionsError, InvalidSceneError
from moirl_ros.core.impedance import capsule_box_distances
from moirl_ros.core.tasks.kuka import check_obstacles
from moirl_ros.nodes.parameters import (check_parameter, check_positive, check_timer_period,
                                        declare_parameters)
from moirl_ros.nodes.qos import LATCHED
from moirl_ros.nodes.rejections import RejectionLog
from moirl_ros.nodes.runner import make_executor, run_node
from moirl_ros.robots import load_robot
from moirl_ros.robots.model import canonical_robot_name
import numpy as np
import pinocchio as pin
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import JointState
from sim_bridge.mujoco_sim import MujocoSim
from sim_bridge.scene import default_scene, load_scene
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

COMMAND_TOPIC = '/effort_controller/commands'
JOINT_STATES_TOPIC = '/joint_states'
SCENE_TOPIC = '/moirl/scene'
#: Largest lag behind the wall clock caught up in one tick (wall s); beyond it the backlog is
#: dropped (a burst of catch-up physics would only delay the next publishes further).
MAX_LAG_S = 0.1
#: Smallest physics step (s): 100 000 steps per simulated second.
MIN_TIMESTEP = 1e-5
#: Seconds between two log lines of the same kind (rejected commands, contacts, lag).
LOG_PERIOD_S = 1.0

STREAM = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
#: Scene edits (a page dragging a box): reliable, volatile, the latest one is what counts.
SCENE_EDITS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE)

#: name -> (default, description); the single source of the parameter table (and --help).
PARAMETERS: dict[str, tuple[object, str]] = {
    'scene_file': ('config/kuka.yaml', 'scene YAML (sim_bridge/scene.py layout: goal, boxes, '
                                       'start), relative to the cwd or share/moirl_ros/; the '
                                       "default is the Kuka task; '' = the robot alone"),
    'start_configuration': (None, 'start joint positions (rad), overrides the scene start; '
                                  'unset = the scene start'),
    'timestep': (0.001, 'physics step (s)'),
    'publish_rate': (250.0, '/joint_states rate (Hz, wall clock; lockstep: before the first '
                            'command only)'),
    'real_time_factor': (1.0, 'simulated s per wall s (> 0)'),
    'lockstep': (False, 'advance physics only on commands, lockstep_period per command'),
    'lockstep_period': (0.01, 'simulated time per command in lockstep (s, multiple of '
                              'timestep)'),
    'command_timeout': (0.2, 'wall s without a good command before the gravity-compensated '
                             'hold (> 0)'),
    'hold_frequency': (5.0, 'natural frequency of the critically damped hold (Hz)'),
    'publish_clock': (False, 'also publish the simulated time on /clock'),
}


class SimNode(Node):
    """The simulated arm as a ROS node (see the module docstring for topics and timing)."""

    def __init__(self) -> None:
        super().__init__('sim_node')
        try:
            self._setup()
        except BaseException:
            self.destroy_node()  # a half-built node must not outlive its failed constructor
            raise

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        # Read-only and typed as the defaults (a params file may write 250 for 250.0).
        self._params = declare_parameters(self, PARAMETERS)
        if self.get_parameter('use_sim_time').value:
            # Its own /clock would be its only clock: it would wait for itself, simulating
            # nothing, without a word.
            raise InvalidOptionsError(
                'parameter use_sim_time: sim_node is the simulation, it runs on the wall clock '
                '(real_time_factor) and makes the simulated time (publish_clock:=true puts it '
                'on /clock); set use_sim_time:=true on the other nodes')
        scene_file = _resolve(self._params['scene_file'])
        if scene_file:
            scene, ignored = load_scene(scene_file)
            if ignored:
                self.get_logger().info(f'{scene_file}: keys ignored by the simulator: '
                                       f'{", ".join(ignored)}')
        else:
            scene = default_scene()
            self.get_logger().warning('no scene_file: simulating the robot alone (no boxes, '
                                      'no goal)')
        start = self._params['start_configuration']
        if start is not None:
            if len(self._floats('start_configuration', start)) != len(scene.joint_names):
                raise InvalidOptionsError(
                    f'parameter start_configuration has {len(start)} values, expected '
                    f'{len(scene.joint_names)} ({", ".join(scene.joint_names)})')
            scene = SceneSpec(name=scene.name, robot_name=scene.robot_name, boxes=scene.boxes,
                              goal=scene.goal, joint_names=scene.joint_names,
                              start=self._floats('start_configuration', start),
                              frame_id=scene.frame_id)
        try:
            _check_scene(scene)
        except InvalidSceneError as exc:
            raise InvalidSceneError(f'scene_file {scene_file}: {exc}') from exc
        self._scene = scene
        timestep = self._positive('timestep')
        # A smaller step cannot keep up with the wall clock: the node would spin at 100 % CPU,
        # unable to serve even SIGINT between its steps.
        check_parameter('timestep', timestep, timestep >= MIN_TIMESTEP, f'>= {MIN_TIMESTEP:g} s')
        self._rate = self._positive('publish_rate')
        check_timer_period('publish_rate', self._rate, 1.0 / self._rate)
        self._rtf = self._positive('real_time_factor')
        self._timeout = self._positive('command_timeout')
        self._lockstep = self._params['lockstep']
        try:
            self._robot = load_robot(scene.robot_name)
            self._sim = MujocoSim(self._robot, scene.geometry, q0=scene.start,
                                  timestep=timestep,
                                  hold_frequency=self._positive('hold_frequency'))
        except NotImplementedError as exc:  # an example-robot-data arm: no MJCF to simulate
            raise InvalidOptionsError(str(exc)) from exc
        if tuple(self._sim.joint_names) != tuple(scene.joint_names):
            raise InvalidOptionsError(f'scene joint names {scene.joint_names} differ from the '
                                      f"robot's {self._sim.joint_names}")
        lockstep_period = self._positive('lockstep_period')
        self._lockstep_steps = 0    # physics steps per command, in lockstep only
        if self._lockstep:
            try:
                self._lockstep_steps = self._sim.steps_per_period(lockstep_period)
            except InvalidOptionsError as exc:
                raise InvalidOptionsError(
                    f'parameter lockstep_period (lockstep is true): {exc}; or choose another '
                    'timestep') from exc
        if self._rate * timestep > self._rtf:
            raise InvalidOptionsError(
                f'parameter publish_rate {self._rate:g} Hz exceeds the physics rate '
                f'{self._rtf / timestep:g} steps per wall s (real_time_factor / timestep)')
        self._dt_ns = int(round(timestep * 1e9))
        self._t0_ns = self.get_clock().now().nanoseconds
        self._steps = 0  # physics steps since start: the simulated clock
        # Sample k >= 1 is published at step round((k - 0.5) x steps_per_sample): half a period
        # before the timer's k-th tick, so timer jitter below half a period moves no sample.
        self._steps_per_sample = self._rtf / (self._rate * timestep)
        self._sample = 1
        self._rejections = RejectionLog(self.get_logger().error,
                                        what=f'effort command on {COMMAND_TOPIC}',
                                        period_s=LOG_PERIOD_S)
        self._contact_ticks = 0
        self._lag_drops = 0.0
        self._commands = 0
        self._resets = 0
        self._last_command_wall: float | None = None

        self._joint_pub = self.create_publisher(JointState, JOINT_STATES_TOPIC, STREAM)
        self._scene_pub = self.create_publisher(SceneMsg, SCENE_TOPIC, LATCHED)
        self._clock_pub = None
        if self._params['publish_clock']:
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock()
            self._clock_pub = self.create_publisher(Clock, '/clock', STREAM)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, STREAM)
        self.create_subscription(SceneMsg, '~/scene', self._on_scene, SCENE_EDITS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._scene_pub.publish(scene_to_msg(scene, stamp=Time(nanoseconds=self._t0_ns)
                                             .to_msg()))
        self._wall_anchor = time.monotonic()  # wall time of simulated step 0 (shifted on lag)
        self._timer = self.create_timer(1.0 / self._rate, self._on_timer)
        self._publish_state()
        self._ready = True
        self.get_logger().info(
            f'simulating {scene.robot_name} in scene {scene.name!r} ({len(scene.boxes)} boxes, '
            f'goal {None if scene.goal is None else np.round(scene.goal, 3).tolist()}), '
            f'{1.0 / timestep:.0f} Hz physics, '
            + (f'lockstep {self._lockstep_steps} steps per command' if self._lockstep else
               f'real-time factor {self._rtf:g}, {self._rate:g} Hz joint states, command '
               f'timeout {self._timeout:g} s'))

    def _positive(self, name: str) -> float:
        return check_positive(name, self._params[name])  # a float: declare_parameters typed it

    def _floats(self, name: str, value) -> np.ndarray:
        if isinstance(value, (str, bytes, bool)) or not hasattr(value, '__len__') or \
                any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise InvalidOptionsError(f'parameter {name} must be a list of numbers, got '
                                      f'{value!r}')
        return np.asarray(value, dtype=float)

    # ------------------------------------------------------------------ physics
    def _advance(self, now: float) -> None:
        """Step the physics up to ``now`` (wall, monotonic) x real-time factor."""
        target = int((now - self._wall_anchor) * self._rtf / self._sim.timestep)
        n = target - self._steps
        max_steps = max(1, int(MAX_LAG_S * self._rtf / self._sim.timestep))
        if n > max_steps:
            # Behind (machine load, a long callback): drop the backlog instead of bursting.
            dropped = n - max_steps
            self._wall_anchor += dropped * self._sim.timestep / self._rtf
            self._lag_drops += dropped * self._sim.timestep
            self.get_logger().warning(
                f'simulation fell behind real time: {self._lag_drops:.3f} s of simulated time '
                'dropped so far', throttle_duration_sec=LOG_PERIOD_S)
            target = self._steps + max_steps
        # Publish at the samples' own step (one per 1/publish_rate wall s): a late tick then
        # publishes the samples it owes, each with its own state and stamp, so the rate holds.
        while True:
            sample = round((self._sample - 0.5) * self._steps_per_sample)
            if sample > target:
                break
            self._step_to(sample)
            self._publish_state()
            self._sample += 1
        self._step_to(target)

    def _step_to(self, step: int) -> None:
        if step > self._steps:
            self._sim.step(step - self._steps)
            self._steps = step

    def _on_timer(self) -> None:
        if self._lockstep:
            if self._commands == 0:
                self._publish_state()  # bootstrap: let a late controller see the start state
            return
        now = time.monotonic()
        self._advance(now)
        if not self._sim.holding and self._last_command_wall is not None \
                and now - self._last_command_wall > self._timeout:
            self._sim.hold()
            self.get_logger().warning(
                f'no effort command for {now - self._last_command_wall:.3f} s (timeout '
                f'{self._timeout:g} s): holding position with gravity compensation')
        self._check_contacts()

    def _on_command(self, msg: Float64MultiArray) -> None:
        if not self._lockstep:
            now = time.monotonic()
            self._advance(now)  # the previous command acts until this one arrived
        was_holding = self._sim.holding
        try:
            self._sim.apply(np.asarray(msg.data, dtype=float))
            accepted = True
        except InvalidCommandError as exc:
            accepted = False
            # Per kind, so a wrong length right after a NaN is still reported.
            self._rejections.reject(
                f'{exc}; keeping the last good command',
                kind='length' if len(msg.data) != self._sim.nq else 'value')
        self._commands += 1
        if accepted and was_holding and self._commands > 1:
            self.get_logger().info('effort commands resumed: torque control')
        if self._lockstep:
            self._sim.step(self._lockstep_steps)
            self._steps += self._lockstep_steps
            self._check_contacts()
            self._publish_state()
        elif accepted:
            self._last_command_wall = now

    # ------------------------------------------------------------------ reset and scenes
    def _on_reset(self, request, response):
        """~/reset: the arm at rest at the scene's start, held until the next command."""
        if not self._lockstep:
            self._advance(time.monotonic())  # the physics up to now, as before a command
        self._sim.reset(self._scene.start)
        self._last_command_wall = None       # no timeout hold to announce: it holds already
        self._resets += 1
        if self._lockstep:
            self._publish_state()            # else the start state would wait for a command
        response.success = True
        response.message = (f'reset to the start of scene {self._scene.name!r}, holding '
                            'until the next command')
        self.get_logger().info(response.message)
        return response

    def _on_scene(self, msg: SceneMsg) -> None:
        """~/scene: simulate a new scene (checked as scene_file is), the arm's state kept."""
        try:
            scene = self._edited_scene(msg)
        except InvalidSceneError as exc:
            self.get_logger().error(f'scene on {self.resolve_topic_name("~/scene")} refused, '
                                    f'keeping scene {self._scene.name!r}: {exc}')
            return
        if not self._lockstep:
            self._advance(time.monotonic())  # the old scene up to now
        rebuilt = self._sim.set_scene(scene.geometry)
        self._scene = scene
        stamp = Time(nanoseconds=self._t0_ns + self._steps * self._dt_ns).to_msg()
        self._scene_pub.publish(scene_to_msg(scene, stamp=stamp))
        self.get_logger().info(
            f'scene {scene.name!r}: {len(scene.boxes)} boxes '
            f'({", ".join(b.name for b in scene.boxes) or "none"}), goal '
            f'{None if scene.goal is None else np.round(scene.goal, 3).tolist()}'
            + (' (model rebuilt)' if rebuilt else ''))

    def _edited_scene(self, msg: SceneMsg) -> SceneSpec:
        """Return the SceneSpec of a ~/scene message, checked (else InvalidSceneError)."""
        new = scene_from_msg(msg)
        old = self._scene
        if canonical_robot_name(new.robot_name) != canonical_robot_name(old.robot_name):
            raise InvalidSceneError(f'robot_name {new.robot_name!r} is not the simulated '
                                    f'robot {old.robot_name!r}')
        if new.frame_id != old.frame_id:
            raise InvalidSceneError(f'frame_id {new.frame_id!r} is not the simulation frame '
                                    f'{old.frame_id!r}')
        if new.joint_names and tuple(new.joint_names) != tuple(old.joint_names):
            raise InvalidSceneError(f'joint_names {list(new.joint_names)} are not the '
                                    f"simulated robot's {list(old.joint_names)}")
        if not new.joint_names and new.start.size:
            raise InvalidSceneError('start_positions without joint_names')
        names = [b.name for b in new.boxes]
        if len(set(names)) != len(names):
            raise InvalidSceneError(f'duplicate box names in {names}')
        scene = SceneSpec(name=new.name or old.name, robot_name=old.robot_name,
                          boxes=new.boxes, goal=new.goal, joint_names=old.joint_names,
                          start=new.start if new.start.size else old.start,
                          frame_id=old.frame_id)
        _check_scene(scene)
        # The arm stays where it is: a box must not appear inside it.
        data = self._robot.model.createData()
        pin.forwardKinematics(self._robot.model, data, self._sim.data.qpos.copy())
        pairs, _ = capsule_box_distances(self._robot, data, scene.boxes, within=0.0)
        hits = [(i, j) for i, j, d, _, _ in pairs if d < 0.0]
        if hits:
            boxes = sorted({repr(scene.boxes[j].name) for _, j in hits})
            links = sorted({self._robot.capsules[i].link for i, _ in hits})
            raise InvalidSceneError(f'obstacle {", ".join(boxes)} would intersect the arm '
                                    f'where it is now ({", ".join(links)})')
        return scene

    def _check_contacts(self) -> None:
        contacts = self._sim.contacts()
        if contacts:
            self._contact_ticks += 1
            worst = max(contacts, key=lambda c: c.penetration)
            self.get_logger().warning(
                f'{worst.robot_geom} penetrates obstacle {worst.obstacle!r} by '
                f'{1e3 * worst.penetration:.1f} mm ({len(contacts)} contacts)',
                throttle_duration_sec=LOG_PERIOD_S)

    # ------------------------------------------------------------------ output
    def _publish_state(self) -> None:
        d = self._sim.data
        stamp = Time(nanoseconds=self._t0_ns + self._steps * self._dt_ns).to_msg()
        msg = JointState()
        msg.header.stamp = stamp
        msg.header.frame_id = self._scene.frame_id
        msg.name = list(self._sim.joint_names)
        msg.position = d.qpos.tolist()
        msg.velocity = d.qvel.tolist()
        msg.effort = d.actuator_force.tolist()
        self._joint_pub.publish(msg)
        if self._clock_pub is not None:
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)

    def destroy_node(self) -> None:
        """Log a one-line summary, then destroy the node."""
        if getattr(self, '_ready', False):
            text = (f'stopping after {self._steps * self._sim.timestep:.3f} s simulated, '
                    f'{self._commands} commands ({self._rejections.count} rejected), '
                    f'{self._resets} resets, '
                    f'{self._contact_ticks} ticks in contact, {self._lag_drops:.3f} s dropped')
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after Ctrl-C the context is shut down: /rosout would refuse the line
                print(f'[sim_node] {text}', file=sys.stderr, flush=True)
        super().destroy_node()


def _check_scene(scene: SceneSpec) -> None:
    """Refuse a scene mpc_node and irl_node would refuse; InvalidSceneError naming why.

    A task scene: they build their task from the /moirl/scene it becomes (a box in the base, a
    start in collision, a goal out of reach). A scene without a goal (the robot among boxes)
    gets the same checks but the goal's.
    """
    if scene.goal is not None:
        task_from_scene_msg(scene_to_msg(scene))
    else:
        check_obstacles(load_robot(scene.robot_name), scene.boxes, scene.start)


def _parser() -> argparse.ArgumentParser:
    lines = [f'  {name} (default {default!r}): {text}'
             for name, (default, text) in PARAMETERS.items()]
    return argparse.ArgumentParser(
        prog='sim_node', formatter_class=argparse.RawDescriptionHelpFormatter,
        description="MuJoCo simulation of the torque-controlled iiwa14 with the scene's "
                    f'boxes and goal. Subscribes {COMMAND_TOPIC} (Float64MultiArray) and '
                    '~/scene (moirl_msgs/Scene: a new scene to simulate), publishes '
                    f'{JOINT_STATES_TOPIC} and {SCENE_TOPIC} (transient_local); service '
                    '~/reset (std_srvs/Trigger: the arm at rest at the start, held).',
        epilog='ROS parameters (--ros-args -p name:=value or --params-file FILE, see '
               'config/sim_node.yaml):\n' + '\n'.join(lines))


def _resolve(path: str) -> str:
    """Resolve a relative scene file: as given if it exists (cwd), else in share/moirl_ros/."""
    if not path or os.path.isabs(path) or os.path.exists(path):
        return path
    try:
        from ament_index_python.packages import get_package_share_directory
        candidate = os.path.join(get_package_share_directory('moirl_ros'), path)
    except (ImportError, LookupError, ValueError):
        return path
    return candidate if os.path.exists(candidate) else path


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C.

    Returns the exit code (0 on a clean stop, 2 for bad parameters, scene or robot).
    """
    # The events executor (half the CPU of the single-threaded one here, bench/bench_sim.py).
    return run_node(SimNode, _parser(), argv, make_spin_executor=make_executor)


if __name__ == '__main__':
    sys.exit(main())
