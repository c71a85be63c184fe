"""hand_guide: hand-guiding a torque-controlled arm by a dragged handle (kinesthetic teaching).

The stand-in, in simulation, for a person moving the robot by hand: while enabled, every
JointState gets the torque of :class:`moirl_ros.core.impedance.ImpedanceController` (gravity
compensation, a damped spring from the end effector to the handle, joint damping, a weak
null-space posture, joint-limit and box avoidance), published on the effort topic that
sim_node (or a real arm's effort controller) takes. The same node would drive a real
torque-controlled arm: nothing in it knows the arm is simulated.

Topics:
  sub ``/joint_states`` (``joint_states_topic``) sensor_msgs/JointState: reliable, depth 1;
      it may name more joints than the robot's (the others are ignored).
  sub ``/moirl/scene`` moirl_msgs/Scene: reliable, transient_local; its boxes are avoided.
  sub ``/moirl/handle`` (``handle_topic``) geometry_msgs/PoseStamped: reliable, depth 1; the
      handle's position in the scene's frame (world); its orientation is not used.
  pub ``/effort_controller/commands`` (``command_topic``) std_msgs/Float64MultiArray: joint
      torques in the robot's joint order, one per JointState while enabled, none while
      disabled. Reliable, depth 1. The controller is told the measured period between the
      states it answers: a slowed loop (a loaded machine) softens instead of oscillating.
  pub ``~/end_effector`` geometry_msgs/PointStamped: the end effector's position, at most
      ``end_effector_rate`` Hz (0 = every JointState), enabled or not. Reliable, depth 1.
  pub ``~/enabled`` std_msgs/Bool: whether the node commands the arm. Reliable,
      transient_local.

Services:
  ``~/enable`` std_srvs/SetBool: true starts guiding, the handle placed at the end effector
      (no jump) until a handle newer than the call arrives; false stops (sim_node then holds
      the arm after its command_timeout). The same happens when the arm jumps (more than
      JUMP_RAD between two joint states: sim_node's ~/reset): the handle is put back at the
      end effector until a newer one arrives.
"""

from __future__ import annotations

import argparse
from dataclasses import fields
import sys
import time

from geometry_msgs.msg import PointStamped, PoseStamped
from moirl_msgs.msg import Scene
from moirl_ros import conversions
from moirl_ros.core.errors import InvalidOptionsError, InvalidSceneError, MoirlError
from moirl_ros.core.impedance import ImpedanceController, ImpedanceGains
from moirl_ros.nodes.parameters import (check_parameter, check_topic_parameter,
                                        check_topic_types, declare_parameters,
                                        parameter_error)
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
from std_msgs.msg import Bool, Float64MultiArray
from std_srvs.srv import SetBool

NODE_NAME = 'hand_guide'
SCENE_TOPIC = '/moirl/scene'
#: Sensor and command streams: the newest sample is what matters.
STREAM = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE)
#: Joint states: sim_node publishes the samples a late tick owes back to back; a few are kept
#: so each gets its command (with depth 1, 6 % of them went unanswered, bench_hand_guide).
STATES = QoSProfile(depth=3, reliability=QoSReliabilityPolicy.RELIABLE)
#: Weight of the newest gap in the smoothed control period (the largest of it and the newest
#: gap is what the controller is told).
PERIOD_SMOOTHING = 0.1
#: A joint that moves more than this between two joint states (rad) did not move: the arm
#: was reset (25 rad/s at 250 Hz, ten times the iiwa's fastest joint).
JUMP_RAD = 0.1
#: The frame handles are taken in when no scene has come yet.
DEFAULT_FRAME = 'world'

_GAINS = ImpedanceGains()
_GAIN_TEXT = {
    'stiffness': 'handle spring (N/m, > 0)',
    'damping_ratio': 'of the handle spring and the box repulsion on the effective mass they '
                     'move (1 = critical, > 0)',
    'max_force': 'largest spring force (N, > 0): what a handle far away pulls with',
    'max_frequency': 'highest natural frequency of the spring and the box repulsion (Hz, '
                     '> 0): softer along light directions, for a loop of a few ms',
    'max_speed': 'speed toward a handle far away (m/s, > 0): the spring force is at most '
                 'the damping times this',
    'joint_damping': 'joint damping rate (1/s, >= 0): torque -c M(q) qdot',
    'orientation_frequency': "spring to the handle's orientation (Hz, >= 0; 0, or a handle "
                             'with an all-zero quaternion: the wrist free)',
    'posture_frequency': 'null-space posture spring about the configuration at enable (Hz, '
                         '>= 0)',
    'speed_fraction': 'a joint above this fraction of its velocity limit is braked (> 0)',
    'speed_damping': 'rate of that brake on the excess speed (1/s, >= 0)',
    'limit_margin': 'joint-limit repulsion starts this far from a limit (rad, > 0)',
    'limit_frequency': 'joint-limit repulsion, critically damped (Hz, >= 0)',
    'box_margin': 'box repulsion starts this far from a box (m, > 0)',
    'box_stiffness': 'box repulsion (N/m, >= 0)',
}

#: name -> (default, description); declared read-only (moirl_ros.nodes.parameters).
PARAMETERS = {
    'robot_name': ('iiwa14', 'robot model (moirl_ros.robots.load_robot)'),
    'enabled': (False, 'guide from the start (else wait for ~/enable)'),
    'joint_states_topic': ('/joint_states', 'sensor_msgs/JointState topic of the robot state'),
    'handle_topic': ('/moirl/handle', 'geometry_msgs/PoseStamped topic of the handle'),
    'command_topic': ('/effort_controller/commands', 'std_msgs/Float64MultiArray joint torque '
                                                     'commands'),
    'end_effector_rate': (30.0, 'most ~/end_effector messages per s (0 = one per JointState)'),
    **{f.name: (getattr(_GAINS, f.name), _GAIN_TEXT[f.name]) for f in fields(ImpedanceGains)},
}


class HandGuide(Node):
    """Hand-guiding controller node (see the module docstring for the interface)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        p = declare_parameters(self, PARAMETERS)
        try:
            gains = ImpedanceGains(**{f.name: p[f.name] for f in fields(ImpedanceGains)})
        except InvalidOptionsError as exc:
            raise parameter_error(exc) from exc
        try:
            self._robot = load_robot(p['robot_name'])
        except MoirlError as exc:
            raise InvalidOptionsError(f'parameter robot_name: {exc}') from exc
        try:
            self._controller = ImpedanceController(self._robot, gains=gains)
        except InvalidOptionsError as exc:
            raise parameter_error(exc) from exc
        rate = p['end_effector_rate']
        check_parameter('end_effector_rate', rate, np.isfinite(rate) and rate >= 0,
                        'a finite number >= 0')
        self._ee_period_ns = 0 if rate == 0 else int(1e9 / rate)
        for name in ('joint_states_topic', 'handle_topic', 'command_topic'):
            check_topic_parameter(name, p[name])
        check_topic_types(self, {
            'joint_states_topic': (p['joint_states_topic'], JointState),
            'handle_topic': (p['handle_topic'], PoseStamped),
            'command_topic': (p['command_topic'], Float64MultiArray)},
            {SCENE_TOPIC: Scene, '~/end_effector': PointStamped, '~/enabled': Bool})
        self._joint_names = list(self._robot.joint_names)
        self._frame = DEFAULT_FRAME
        self._enabled = False
        self._enable_time: Time | None = None
        self._handle: np.ndarray | None = None     # None: at the end effector on the next state
        self._handle_rotation: np.ndarray | None = None   # None: the orientation at enable
        self._last_ee_ns: int | None = None
        self._last_state_wall: float | None = None
        self._last_q: np.ndarray | None = None
        self._period: float | None = None       # smoothed wall s between answered states
        self._states = 0
        self._commands = 0
        self._state_rejections = RejectionLog(self.get_logger().error, what='JointState',
                                              period_s=1.0)
        self._handle_rejections = RejectionLog(self.get_logger().error,
                                               what=f'handle on {p["handle_topic"]}',
                                               period_s=1.0)
        self._command_pub = self.create_publisher(Float64MultiArray, p['command_topic'], STREAM)
        self._ee_pub = self.create_publisher(PointStamped, '~/end_effector', STREAM)
        self._enabled_pub = self.create_publisher(Bool, '~/enabled', LATCHED)
        self.create_subscription(Scene, SCENE_TOPIC, self._on_scene, LATCHED)
        self.create_subscription(PoseStamped, p['handle_topic'], self._on_handle, STREAM)
        self.create_subscription(JointState, p['joint_states_topic'], self._on_joint_state,
                                 STATES)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self._set_enabled(p['enabled'])
        g = gains
        self.get_logger().info(
            f'hand-guiding {self._robot.name}: spring {g.stiffness:g} N/m (at most '
            f'{g.max_force:g} N), damping ratio {g.damping_ratio:g}, '
            f'{"enabled" if self._enabled else "disabled (call ~/enable)"}; commands on '
            f'{p["command_topic"]}, handle on {p["handle_topic"]}')

    # ------------------------------------------------------------------ inputs
    def _on_scene(self, msg: Scene) -> None:
        try:
            scene = conversions.scene_from_msg(msg)
            if canonical_robot_name(scene.robot_name) != self._robot.name:
                raise InvalidSceneError(f'scene {scene.name!r} is for robot '
                                        f'{scene.robot_name!r}, this node guides '
                                        f'{self._robot.name!r}')
        except MoirlError as exc:
            self.get_logger().error(f'scene rejected, keeping the previous one: {exc}')
            return
        self._controller.set_boxes(scene.boxes)
        self._frame = scene.frame_id
        self.get_logger().info(f'scene {scene.name!r}: avoiding {len(scene.boxes)} boxes '
                               f'({", ".join(b.name for b in scene.boxes) or "none"}), '
                               f'handles in frame {self._frame!r}')

    def _on_handle(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        if frame != self._frame:
            self._handle_rejections.reject(
                f'frame_id {frame!r} is not the scene frame {self._frame!r}', kind='frame')
            return
        p = msg.pose.position
        xyz = np.array([p.x, p.y, p.z], dtype=float)
        if not np.isfinite(xyz).all():
            self._handle_rejections.reject(f'position {xyz.tolist()} is not finite',
                                           kind='value')
            return
        o = msg.pose.orientation
        wxyz = np.array([o.w, o.x, o.y, o.z], dtype=float)
        norm = float(np.linalg.norm(wxyz))
        if not np.isfinite(wxyz).all() or (norm != 0.0 and abs(norm - 1.0) > 1e-3):
            self._handle_rejections.reject(f'orientation {wxyz.tolist()} (w, x, y, z) is not a '
                                           'unit quaternion (all zeros: position only)',
                                           kind='orientation')
            return
        if not self._enabled:
            return
        stamp = Time.from_msg(msg.header.stamp)
        if stamp.nanoseconds and self._enable_time is not None \
                and stamp < self._enable_time:
            return  # from before the enable: the handle stays where the arm was
        self._handle = xyz
        self._handle_rotation = None if norm == 0.0 else pin.Quaternion(
            wxyz[0], wxyz[1], wxyz[2], wxyz[3]).toRotationMatrix()

    def _on_enable(self, request, response):
        was = self._enabled
        self._set_enabled(bool(request.data))
        response.success = True
        if self._enabled:
            response.message = ('already enabled' if was else
                                'enabled: the handle starts at the end effector')
        else:
            response.message = 'disabled' if was else 'already disabled'
        return response

    def _set_enabled(self, enabled: bool) -> None:
        if enabled and not self._enabled:
            self._enable_time = self.get_clock().now()
            self._handle = None             # at the end effector on the next state
        self._enabled = enabled
        self._enabled_pub.publish(Bool(data=enabled))
        self.get_logger().info('enabled: guiding the arm' if enabled else
                               'disabled: no commands')

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q, v, _ = conversions.joint_state_arrays(msg, joint_names=self._joint_names)
        except MoirlError as exc:
            self._state_rejections.reject(str(exc))
            return
        self._states += 1
        now = time.monotonic()
        if self._last_state_wall is not None:
            # The torque acts until the next state is answered: the period the controller
            # must stay stable at (a loaded machine answers fewer states).
            gap = now - self._last_state_wall
            self._period = gap if self._period is None else max(
                gap, (1.0 - PERIOD_SMOOTHING) * self._period + PERIOD_SMOOTHING * gap)
        self._last_state_wall = now
        jumped = self._last_q is not None and \
            float(np.max(np.abs(q - self._last_q))) > JUMP_RAD
        self._last_q = q
        ee = None
        if self._enabled:
            if jumped and self._handle is not None:
                # A reset arm (sim_node ~/reset, a restarted robot): not pulled back to where
                # the handle was; it stays put until the next handle.
                self._handle = None
                self._enable_time = self.get_clock().now()
                self.get_logger().warning(f'the arm jumped (more than {JUMP_RAD:g} rad between '
                                          'two joint states): handle put back at the end '
                                          'effector')
            if self._handle is None:
                self._handle_rotation = None
                self._handle = self._controller.ee_position(q)
                self._controller.set_posture(q)
                self.get_logger().info(f'handle placed at the end effector '
                                       f'{np.round(self._handle, 4).tolist()}')
            tau = self._controller.torque(q, v, self._handle, period=self._period,
                                          orientation=self._handle_rotation)
            self._command_pub.publish(Float64MultiArray(data=tau.tolist()))
            self._commands += 1
            ee = self._controller.last.ee_position
        self._publish_end_effector(msg, q, ee)

    def _publish_end_effector(self, msg: JointState, q: np.ndarray,
                              ee: np.ndarray | None) -> None:
        now = self.get_clock().now().nanoseconds
        if self._ee_period_ns and self._last_ee_ns is not None \
                and now - self._last_ee_ns < self._ee_period_ns:
            return
        self._last_ee_ns = now
        if ee is None:
            ee = self._controller.ee_position(q)
        out = PointStamped()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self._frame
        out.point.x, out.point.y, out.point.z = (float(c) for c in ee)
        self._ee_pub.publish(out)

    def destroy_node(self) -> None:
        """Log a one-line summary, then destroy the node."""
        if hasattr(self, '_commands'):
            text = (f'stopping after {self._states} joint states, {self._commands} commands, '
                    f'{self._handle_rejections.count} handles and '
                    f'{self._state_rejections.count} joint states rejected')
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after Ctrl-C the context is shut down: /rosout would refuse the line
                print(f'[{NODE_NAME}] {text}', file=sys.stderr, flush=True)
        super().destroy_node()


def _parser() -> argparse.ArgumentParser:
    lines = [f'  {name} (default {default!r}): {text}'
             for name, (default, text) in PARAMETERS.items()]
    return argparse.ArgumentParser(
        prog=NODE_NAME, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Hand-guiding of a torque-controlled arm: gravity compensation and a '
                    'Cartesian spring from the end effector to a handle '
                    '(geometry_msgs/PoseStamped), with damping, joint-limit and box '
                    'avoidance; torques on the effort topic while enabled (~/enable, '
                    'std_srvs/SetBool).',
        epilog='ROS parameters (--ros-args -p name:=value or --params-file FILE, see '
               'config/hand_guide.yaml):\n' + '\n'.join(lines))


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C.

    Returns the exit code (0 on a clean stop, 2 for bad parameters).
    """
    # The events executor: a callback per 250 Hz joint state, at half the CPU (bench_sim.py).
    return run_node(HandGuide, _parser(), argv, make_spin_executor=make_executor)


if __name__ == '__main__':
    sys.exit(main())
