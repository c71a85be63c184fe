"""teach_ui: the teaching page in the browser, and the teaching cycle as ROS services.

Serves http://``host``:``port`` (viser; loopback by default). The page draws the arm (its
collision capsules) from ``/joint_states``, the scene from ``/moirl/scene``, the plan from
``/moirl/planned_trajectory``, the last take from ``/moirl/demonstration`` and the executed
path; its buttons Record, Stop, Learn, Execute, Reset and Undo run the teaching cycle
(moirl_ros.teach.session), which is also ``~/record``, ``~/stop``, ``~/learn``, ``~/execute``,
``~/reset``, ``~/undo``, ``~/grab`` and ``~/release`` (std_srvs/Trigger), so a session runs
without the browser too. The handle the person drags goes out on ``/moirl/handle``
(geometry_msgs/PoseStamped) to hand_guide; a dragged goal or box goes to sim_node as a new
scene. For RViz and Foxglove: ``/robot_description`` (std_msgs/String, transient_local) and
``/moirl/markers`` (visualization_msgs/MarkerArray: boxes, goal, plan, last take).
Design: docs/teaching.md.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import math
import socket
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus, Scene
from moirl_ros import conversions
from moirl_ros.core.errors import InvalidOptionsError, MoirlError
from moirl_ros.nodes.irl_node import versions_qos, VERSIONS_TOPIC
from moirl_ros.nodes.parameters import (check_parameter, check_positive, check_timer_period,
                                        check_topic_parameter, declare_parameters)
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS
from moirl_ros.nodes.runner import run_node
from moirl_ros.robots import load_robot
from moirl_ros.teach import markers
from moirl_ros.teach.console import console_html, WeightVersion
from moirl_ros.teach.page import ee_path, moved_box, PageCallbacks, TeachPage
from moirl_ros.teach.session import Answer, Mode, PERSON_HOLDS, TeachSession
import numpy as np
import pinocchio as pin
from rclpy.node import Node
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

#: Streams (joint states, plans, the handle): the newest sample is what matters.
STREAM = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE)
#: Weight versions the console keeps (irl_node's max_versions default).
MAX_VERSIONS = 200
#: Log lines: the page is served; every node the teaching cycle calls is there.
PAGE_READY = 'teaching page on http://'
LOOP_READY = 'every node of the loop is up'
#: The executed path keeps one point per this many seconds of joint states.
EXECUTION_PERIOD_S = 0.02

#: name -> (default, description); declared read-only (moirl_ros.nodes.parameters).
PARAMETERS = {
    'host': ('127.0.0.1', "the page's bind address: loopback unless you open it (0.0.0.0 "
                          'serves every interface, see docs/teaching.md#exposure)'),
    'port': (8080, "the page's TCP port (0: any free one, logged)"),
    'page_rate': (30.0, 'frames per second the page is drawn at'),
    'markers_rate': (5.0, 'how often /moirl/markers is published when something changed (Hz)'),
    'robot_name': ('iiwa14', 'robot drawn until a scene names one'),
    'joint_states_topic': ('/joint_states', 'sensor_msgs/JointState topic of the arm'),
    'handle_topic': ('/moirl/handle', 'geometry_msgs/PoseStamped topic of the handle'),
    'recorder': ('/demo_recorder', 'demo_recorder node (its ~/start and ~/stop; mode service)'),
    'learner': ('/irl_node', 'irl_node node (its ~/learn and ~/undo)'),
    'sim': ('/sim_node', 'sim_node node (its ~/reset and ~/scene)'),
    'mpc': ('/mpc_node', 'the learner mpc_node (its ~/enable and ~/active_weights)'),
    'guide': ('/hand_guide', 'hand_guide node (its ~/enable)'),
}


def _check_bind(host: str, port: int) -> None:
    """Raise InvalidOptionsError naming host/port when this host cannot serve on them."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        with socket.socket(family, socket.SOCK_STREAM) as probe:
            probe.bind((host, port))
    except OSError as exc:
        raise InvalidOptionsError(f'parameters host/port: cannot serve http://{host}:{port}: '
                                  f'{exc.strerror or exc}') from exc


class RosActions:
    """The session's requests as service calls; answers are logged on the page and the node.

    Args:
        node: the node the clients belong to.
        say: where an answer goes (the page's log and the node's).
    """

    def __init__(self, node: Node, say):
        p = node.params
        self._say = say
        self._clients = {
            'record_start': node.create_client(Trigger, f"{p['recorder']}/start"),
            'record_stop': node.create_client(Trigger, f"{p['recorder']}/stop"),
            'learn': node.create_client(Trigger, f"{p['learner']}/learn"),
            'undo': node.create_client(Trigger, f"{p['learner']}/undo"),
            'sim_reset': node.create_client(Trigger, f"{p['sim']}/reset"),
            'mpc_enable': node.create_client(SetBool, f"{p['mpc']}/enable"),
            'guide_enable': node.create_client(SetBool, f"{p['guide']}/enable"),
        }

    def missing(self) -> list[str]:
        """Return the nodes whose services are not available yet, sorted."""
        return sorted({c.srv_name.rsplit('/', 1)[0] for c in self._clients.values()
                       if not c.service_is_ready()})

    def _call(self, name: str, request) -> None:
        client = self._clients[name]
        if not client.service_is_ready():
            self._say(f'{client.srv_name} is not available: is the node running?', error=True)
            return
        future = client.call_async(request)

        def answered(done) -> None:
            response = done.result()
            if response is not None and not response.success:
                self._say(f'{client.srv_name}: {response.message}', error=True)
            elif response is not None and response.message:
                self._say(f'{client.srv_name}: {response.message}')
        future.add_done_callback(answered)

    def record_start(self) -> None:
        self._call('record_start', Trigger.Request())

    def record_stop(self) -> None:
        self._call('record_stop', Trigger.Request())

    def learn(self) -> None:
        self._call('learn', Trigger.Request())

    def undo(self) -> None:
        self._call('undo', Trigger.Request())

    def sim_reset(self) -> None:
        self._call('sim_reset', Trigger.Request())

    def mpc_enable(self, on: bool) -> None:
        self._call('mpc_enable', SetBool.Request(data=on))

    def guide_enable(self, on: bool) -> None:
        self._call('guide_enable', SetBool.Request(data=on))


class TeachUiNode(Node):
    """The teaching page and cycle (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('teach_ui')
        self._page = None
        try:
            self._setup()
        except BaseException:
            self._close_page()
            self.destroy_node()
            raise

    def _setup(self) -> None:
        p = self.params = declare_parameters(self, PARAMETERS)
        port = p['port']
        check_parameter('port', port, 0 <= port <= 65535, 'a TCP port, 1-65535 (0: any free one)')
        for name in ('page_rate', 'markers_rate'):
            check_timer_period(name, p[name], 1.0 / check_positive(name, p[name]))
        for name in ('joint_states_topic', 'handle_topic'):
            check_topic_parameter(name, p[name])
        for name in ('recorder', 'learner', 'sim', 'mpc', 'guide'):
            check_topic_parameter(name, p[name] + '/x')  # a node name, as a topic prefix
        self._robot = load_robot(p['robot_name'])
        self._data = pin.Data(self._robot.model)
        self._lock = threading.RLock()   # the session: viser's threads and the executor's
        self._scene = None               # SceneSpec of /moirl/scene
        self._scene_msg = None
        self._plan = None
        self._take = None
        self._execution: list[np.ndarray] = []
        self._last_execution_t = 0.0
        self._versions: list[WeightVersion] = []
        self._current_version: int | None = None
        self._last_take_id = ''
        self._curve: list[tuple[float, float, float]] = []
        self._markers_dirty = True
        self._q: np.ndarray | None = None

        self._actions = RosActions(self, self._say)
        self._session = TeachSession(self._actions)
        self._handle_pub = self.create_publisher(PoseStamped, p['handle_topic'], STREAM)
        description = self.create_publisher(String, '/robot_description', LATCHED)
        description.publish(String(data=self._robot.urdf or ''))
        self._markers_pub = self.create_publisher(MarkerArray, '/moirl/markers', LATCHED)
        self._scene_edit_pub = self.create_publisher(Scene, f"{p['sim']}/scene", 10)

        _check_bind(p['host'], port)  # viser would try port after port on an address not ours
        try:
            self._page = TeachPage(self._robot, PageCallbacks(
                button=self._on_button, grab=lambda: self._run('grab'),
                handle=self._on_handle, release=lambda: self._run('release'),
                move_goal=self._on_move_goal, move_box=self._on_move_box),
                host=p['host'], port=port, rate_hz=p['page_rate'])
        except OSError as exc:
            raise InvalidOptionsError(f"parameters host/port: cannot serve http://{p['host']}:"
                                      f'{port}: {exc}') from exc
        if port and self._page.server.get_port() != port:  # viser takes the next free one
            raise InvalidOptionsError(f'parameter port: {port} is in use (another teach_ui?)')
        port = self._page.server.get_port()

        # Raw: 250 joint states a second, of which the page draws 30; decoding each one took a
        # quarter of a core from the loop's 2 (docs/teaching.md#speed).
        self.create_subscription(JointState, p['joint_states_topic'], self._on_joint_state,
                                 STREAM, raw=True)
        self._state_due = 0.0
        self.create_subscription(Scene, '/moirl/scene', self._on_scene, LATCHED)
        self.create_subscription(JointTrajectory, '/moirl/planned_trajectory', self._on_plan,
                                 STREAM)
        self.create_subscription(Demonstration, '/moirl/demonstration', self._on_take,
                                 DEMONSTRATION_QOS)
        self.create_subscription(CostWeights, '/moirl/weights', self._on_weights, LATCHED)
        self.create_subscription(CostWeights, VERSIONS_TOPIC,
                                 lambda m: self._on_weights(m, current=False),
                                 versions_qos(MAX_VERSIONS))
        self.create_subscription(IrlStatus, '/moirl/irl_status', self._on_status, STATUS_QOS)
        self.create_subscription(CostWeights, f"{p['mpc']}/active_weights",
                                 self._on_active_weights, LATCHED)
        for name in ('record', 'stop', 'learn', 'execute', 'reset', 'undo', 'grab', 'release'):
            self.create_service(Trigger, f'~/{name}',
                                lambda request, response, n=name: self._on_service(n, response))
        self.create_timer(1.0 / p['markers_rate'], self._publish_markers)
        self._missing: list[str] | None = None
        self.create_timer(0.5, self._check_nodes)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._frames = (time.monotonic(), 0)
        self.create_timer(1.0, self._report)
        self.get_logger().info(f"{PAGE_READY}{p['host']}:{port}")

    def _check_nodes(self) -> None:
        """Say on the page which nodes the cycle cannot reach yet, and when all are up."""
        missing = self._actions.missing()
        if missing == self._missing:
            return
        self._missing = missing
        if missing:
            self._page.set_status('waiting for ' + ', '.join(missing))
        else:
            self.get_logger().info(LOOP_READY)
            self._show_mode(self._session.mode)

    def _report(self) -> None:
        """Publish the page's frame rate on /diagnostics (the ROS convention)."""
        now, frames = time.monotonic(), self._page.frames
        rate = (frames - self._frames[1]) / max(now - self._frames[0], 1e-9)
        self._frames = (now, frames)
        status = DiagnosticStatus(name=f'{self.get_name()}: page', hardware_id='teach_ui',
                                  level=DiagnosticStatus.OK, message=f'{rate:.0f} frames/s',
                                  values=[KeyValue(key='frames_per_s', value=f'{rate:.3f}'),
                                          KeyValue(key='clients', value=str(
                                              len(self._page.server.get_clients())))])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(array)

    # ------------------------------------------------------------------ the cycle
    def _run(self, action: str) -> Answer:
        with self._lock:
            answer = getattr(self._session, action)()
            mode = self._session.mode
            if action == 'execute' and answer.accepted:
                self._execution = []
                self._page.set_path('execution', None)
        self._say(answer.message, error=not answer.accepted)
        self._show_mode(mode)
        return answer

    def _on_button(self, name: str) -> None:
        self._run(name.lower())

    def _on_service(self, name: str, response):
        answer = self._run(name)
        response.success, response.message = answer.accepted, answer.message
        return response

    def _show_mode(self, mode: Mode) -> None:
        text = {Mode.IDLE: '**idle**: the simulator holds the arm',
                Mode.GUIDING: '**you have the arm** (not recording): drag the handle',
                Mode.RECORDING: '**recording**: drag the handle, then Stop',
                Mode.EXECUTING: '**the MPC has the arm**: grab the handle to correct it',
                Mode.CORRECTING: '**you have the arm: correction**, the MPC waits; let go '
                                 'to hand it back'}[mode]
        self._page.set_status(text)
        self._page.set_holder('person' if mode in PERSON_HOLDS else
                              'mpc' if mode is Mode.EXECUTING else 'none')

    def _say(self, text: str, *, error: bool = False) -> None:
        if error:   # one call site per severity: rclpy refuses to change it between calls
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        if self._page is not None:
            self._page.log(('**!** ' if error else '') + text)

    # ------------------------------------------------------------------ the page
    def _on_handle(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        self._handle_pub.publish(conversions.handle_to_msg(
            position, wxyz, frame_id=self._scene.frame_id if self._scene is not None else 'world',
            stamp=self.get_clock().now().to_msg()))

    def _on_move_goal(self, position: np.ndarray) -> None:
        if self._scene is not None:
            self._send_scene(replace(self._scene, goal=np.asarray(position, float)),
                             f'goal to {np.round(position, 3).tolist()}')

    def _on_move_box(self, name: str, position: np.ndarray) -> None:
        if self._scene is not None:
            self._send_scene(replace(self._scene, boxes=moved_box(self._scene.boxes, name,
                                                                  position)),
                             f'box {name!r} to {np.round(position, 3).tolist()}')

    def _send_scene(self, scene, what: str) -> None:
        try:
            msg = conversions.scene_to_msg(scene, stamp=self.get_clock().now().to_msg())
        except MoirlError as exc:
            self._say(f'scene edit refused: {exc}', error=True)
            return
        self._scene_edit_pub.publish(msg)
        self._say(f'scene edit sent to {self.params["sim"]}: {what}')

    # ------------------------------------------------------------------ from the nodes
    def _on_joint_state(self, data: bytes) -> None:
        now = time.monotonic()
        if now < self._state_due:
            return
        self._state_due = now + 0.5 / self.params['page_rate']
        msg = deserialize_message(data, JointState)
        try:
            q = conversions.joint_state_arrays(msg, joint_names=self._robot.joint_names,
                                               require_velocity=False).position
        except MoirlError:
            return  # recorder and MPC report bad joint states; the page draws the last good one
        self._q = q
        self._page.set_joint_positions(q)
        if self._session.mode is Mode.EXECUTING and \
                now - self._last_execution_t >= EXECUTION_PERIOD_S:
            self._last_execution_t = now
            self._execution.append(ee_path(self._robot, self._data, q[None])[0])
            self._page.set_path('execution', np.array(self._execution))

    def _on_scene(self, msg: Scene) -> None:
        try:
            scene = conversions.scene_from_msg(msg)
        except MoirlError as exc:
            self._say(f'scene rejected: {exc}', error=True)
            return
        if scene.robot_name != self._robot.name and scene.robot_name:
            self._say(f'scene robot {scene.robot_name!r}: the page draws {self._robot.name!r}',
                      error=True)
        self._scene, self._scene_msg = scene, msg
        self._page.set_scene(scene.boxes, scene.goal)
        self._markers_dirty = True

    def _positions(self, names, points) -> np.ndarray | None:
        """(K, nq) positions of trajectory points in the robot's joint order, None if not."""
        names = list(names)
        try:
            order = [names.index(j) for j in self._robot.joint_names]
        except ValueError:
            return None
        qs = np.array([[p.positions[i] for i in order] for p in points if len(p.positions)
                       == len(names)])
        return qs if len(qs) and np.isfinite(qs).all() else None

    def _on_plan(self, msg: JointTrajectory) -> None:
        qs = self._positions(msg.joint_names, msg.points)
        if qs is not None:
            self._plan = ee_path(self._robot, self._data, qs)
            self._page.set_path('plan', self._plan)
            self._markers_dirty = True

    def _on_take(self, msg: Demonstration) -> None:
        qs = self._positions(msg.joint_names, msg.trajectory.points)
        if qs is None:
            return
        self._take = ee_path(self._robot, self._data, qs)
        self._last_take_id = msg.id
        self._page.set_path('take', self._take)
        self._say(f'take {msg.id}: {len(qs)} knots')
        self._markers_dirty = True

    def _on_weights(self, msg: CostWeights, *, current: bool = True) -> None:
        """Show a weight version: the learner's current one, or one of its kept history."""
        try:
            weights = conversions.weights_from_msg(msg)
        except MoirlError as exc:
            self._say(f'CostWeights rejected: {exc}', error=True)
            return
        version = msg.version or len(self._versions) + 1
        known = {v.version: v for v in self._versions}
        if version not in known or dict(known[version].weights) != weights:
            take = msg.demonstration_id or self._last_take_id
            self._versions = sorted([v for v in self._versions if v.version != version]
                                    + [WeightVersion(version, weights, take)],
                                    key=lambda v: v.version)
        if current:
            self._current_version = version
        self._page.set_console(console_html(self._versions, current=self._current_version))

    def _on_status(self, msg: IrlStatus) -> None:
        if not (math.isfinite(msg.m2) and math.isfinite(msg.cost_gap)):
            return
        self._curve.append((len(self._curve) + 1, msg.m2, msg.cost_gap))
        it, m2, gap = zip(*self._curve)
        self._page.set_curve(it, m2, gap)

    def _on_active_weights(self, msg: CostWeights) -> None:
        stamp = conversions.time_to_seconds(msg.header.stamp)
        with self._lock:
            latency = self._session.on_active_weights(stamp, list(msg.values))
            text = self._session.latency_text()
        self._page.set_latency(text)
        if latency is not None:
            self._say(f'correction -> MPC on new weights: {latency:.2f} s')

    def _publish_markers(self) -> None:
        if not self._markers_dirty:
            return
        self._markers_dirty = False
        frame = self._scene.frame_id if self._scene is not None else 'world'
        self._markers_pub.publish(markers.marker_array(
            self._scene, plan=self._plan, take=self._take, frame_id=frame,
            stamp=self.get_clock().now().to_msg()))

    def _close_page(self) -> None:
        if self._page is not None:
            self._page.close()
            self._page = None

    def destroy_node(self) -> None:
        self._close_page()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='teach_ui', description='The teaching page (viser) and the teaching cycle as '
        'ROS services. Parameters: -p host:=127.0.0.1 -p port:=8080 ... '
        '(config/teach_ui.yaml).')
    return run_node(TeachUiNode, parser, argv)


if __name__ == '__main__':
    sys.exit(main())
