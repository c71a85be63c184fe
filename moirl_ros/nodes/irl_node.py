"""irl_node: learns cost weights from demonstrations with MO-IRL, online.

Subscribes ``/moirl/demonstration`` (moirl_msgs/Demonstration); publishes ``/moirl/weights``
(moirl_msgs/CostWeights, transient_local: a late-joining MPC gets the latest weights) after every
accepted step and ``/moirl/irl_status`` (moirl_msgs/IrlStatus) after every iteration. Learning
runs in a worker thread that owns the learner; callbacks only enqueue, so the node stays
responsive. Every accepted step writes the weights and demonstrations to ``state_dir``, which is
reloaded at start: a killed node resumes where it was.
"""

from __future__ import annotations

import argparse
import dataclasses
import queue
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rcl_interfaces.msg import ParameterDescriptor
from std_srvs.srv import Trigger

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus
from moirl_ros import conversions
from moirl_ros.core.errors import MoirlError
from moirl_ros.core.irl.moirl import MoIrl, MoIrlOptions
from moirl_ros.core.tasks import get_task
from moirl_ros.learning_state import LearningState

#: MO-IRL options that may be unset (None); as ROS parameters, a value <= 0 means unset.
OPTIONAL_OPTIONS = {'window': int, 'max_growth': float, 'upper_bound': float,
                    'cost_gap_tol': float}

#: Demonstrations are few and precious: keep them all for late joiners and never drop one.
DEMONSTRATION_QOS = QoSProfile(depth=100, history=QoSHistoryPolicy.KEEP_LAST,
                               reliability=QoSReliabilityPolicy.RELIABLE,
                               durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: The latest weights are state: a late joiner needs them.
WEIGHTS_QOS = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
STATUS_QOS = QoSProfile(depth=50, reliability=QoSReliabilityPolicy.RELIABLE)


def option_parameters(defaults: MoIrlOptions) -> dict[str, object]:
    """ROS parameter defaults ('moirl.<field>') for every MO-IRL option."""
    params = {}
    for field in dataclasses.fields(MoIrlOptions):
        value = getattr(defaults, field.name)
        if field.name in OPTIONAL_OPTIONS:
            value = OPTIONAL_OPTIONS[field.name](0) if value is None else value
        params[f'moirl.{field.name}'] = value
    return params


def options_from_parameters(values: dict[str, object]) -> MoIrlOptions:
    """MoIrlOptions from 'moirl.<field>' parameter values (validated by MoIrlOptions)."""
    kwargs = {}
    for name, value in values.items():
        field = name.removeprefix('moirl.')
        if field in OPTIONAL_OPTIONS and value <= 0:
            value = None
        kwargs[field] = value
    return MoIrlOptions(**kwargs)


class IrlNode(Node):
    """MO-IRL over topics; one learner over all demonstrations received so far."""

    def __init__(self) -> None:
        super().__init__('irl_node')
        self.declare_parameter('task', 'kuka', ParameterDescriptor(
            description='task whose features and MO-IRL defaults are used (kuka, pm1, ...)'))
        task_name = self.get_parameter('task').value
        self._task_name = task_name
        self._defaults = get_task(task_name).irl_options()
        self.declare_parameter('state_dir', '', ParameterDescriptor(
            description="directory for weights and demonstrations; '' keeps nothing"))
        self.declare_parameter('seed', 0)
        self.declare_parameter('oc_max_iter', 100)
        self.declare_parameter('oc_tol', 1e-6)
        self.declare_parameter('demonstration_topic', '/moirl/demonstration')
        for name, value in option_parameters(self._defaults).items():
            self.declare_parameter(name, value)
        try:
            self._options = options_from_parameters(
                {n: self.get_parameter(n).value for n in option_parameters(self._defaults)})
        except (MoirlError, TypeError) as exc:
            raise SystemExit(f'irl_node: invalid MO-IRL parameter: {exc}') from exc
        self._oc_max_iter = int(self.get_parameter('oc_max_iter').value)
        self._oc_tol = float(self.get_parameter('oc_tol').value)
        if self._oc_max_iter < 1 or not self._oc_tol > 0:
            raise SystemExit('irl_node: oc_max_iter must be >= 1 and oc_tol > 0')
        self._rng = np.random.default_rng(int(self.get_parameter('seed').value))
        state_dir = self.get_parameter('state_dir').value
        self._state = LearningState(state_dir) if state_dir else None

        self._weights_pub = self.create_publisher(CostWeights, '/moirl/weights', WEIGHTS_QOS)
        self._status_pub = self.create_publisher(IrlStatus, '/moirl/irl_status', STATUS_QOS)
        self.create_subscription(Demonstration, self.get_parameter('demonstration_topic').value,
                                 self._on_demonstration, DEMONSTRATION_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)

        self._inbox: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._learner: MoIrl | None = None
        self._seen_ids: set[str] = set()
        self._n_saved = 0
        self._ocps = {}
        if self._state is not None:
            self._resume()
        self._worker = threading.Thread(target=self._work, name='moirl-worker', daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ callbacks: enqueue only
    def _on_demonstration(self, msg: Demonstration) -> None:
        self._inbox.put(('demonstration', msg, time.monotonic()))

    def _on_reset(self, request, response):
        done = threading.Event()
        self._inbox.put(('reset', done, time.monotonic()))
        response.success = done.wait(timeout=30.0)
        response.message = 'learner reset' if response.success else 'reset timed out'
        return response

    # ------------------------------------------------------------------ worker
    def _resume(self) -> None:
        saved = self._state.load_demonstrations()
        record = self._state.load_weights()
        for raw in saved:
            self._inbox.put(('demonstration', deserialize_message(raw, Demonstration), None))
        self._n_saved = len(saved)
        self._resume_weights = record
        self.get_logger().info(
            f'resuming from {self._state.root}: {len(saved)} demonstration(s), '
            + (f'weights of iteration {record["iteration"]}' if record else 'no weights'))

    def _new_learner(self, feature_names) -> MoIrl:
        weights0 = None
        record = getattr(self, '_resume_weights', None)
        if record is not None and tuple(record['feature_names']) == tuple(feature_names):
            weights0 = np.maximum(np.asarray(record['values']), 1e-12)
        self._resume_weights = None
        return MoIrl(feature_names, options=self._options, rng=self._rng, weights0=weights0)

    def _add(self, msg: Demonstration, arrived: float | None) -> None:
        if msg.id in self._seen_ids:
            return  # a transient_local replay of one we already learn from
        try:
            trajectory, _, scene = conversions.demonstration_from_msg(msg)
            # One problem per (scene, length), built once and reused by later demonstrations.
            key = (serialize_message(scene), trajectory.horizon)
            if key not in self._ocps:
                task = conversions.task_from_scene_msg(scene, task=self._task_name)
                task.check_demonstration(trajectory)
                self._ocps[key] = task.make_ocp(x0=trajectory.xs[0], horizon=trajectory.horizon)
            ocp = self._ocps[key]
            if self._learner is None:
                self._learner = self._new_learner(ocp.feature_names)
            self._learner.add_demonstration(
                trajectory, features=ocp,
                oc=ocp.oc(x0=trajectory.xs[0], max_iter=self._oc_max_iter, tol=self._oc_tol))
        except MoirlError as exc:
            self.get_logger().error(f'demonstration {msg.id!r} rejected: {exc}')
            return
        self._seen_ids.add(msg.id)
        if self._state is not None and arrived is not None:
            self._state.save_demonstration(self._n_saved, msg.id, serialize_message(msg))
            self._n_saved += 1
        self.get_logger().info(
            f'demonstration {msg.id!r}: {trajectory.horizon} knots, learning from '
            f'{self._learner.n_demonstrations} demonstration(s)')
        if arrived is None:
            self._publish_weights(0)

    def _reset(self) -> None:
        self._learner = None
        self._seen_ids.clear()
        self._n_saved = 0
        if self._state is not None:
            self._state.clear()
        self.get_logger().info('learner reset: weights and demonstrations forgotten')

    def _work(self) -> None:
        while not self._stop.is_set():
            busy = self._learner is not None and not self._learner.done
            try:
                kind, payload, arrived = self._inbox.get(timeout=0.0 if busy else 0.2)
            except queue.Empty:
                if busy:
                    self._iterate()
                continue
            if kind == 'reset':
                self._reset()
                payload.set()
            else:
                self._add(payload, arrived)

    def _iterate(self) -> None:
        learner = self._learner
        try:
            record = learner.step()
        except MoirlError as exc:
            self.get_logger().error(f'MO-IRL iteration failed: {exc}')
            learner._done = True  # noqa: SLF001 -- stop this run, keep the accepted weights
            return
        if record.accepted:
            if self._state is not None:
                self._state.save_weights(iteration=record.iteration,
                                         feature_names=learner.feature_names,
                                         values=learner.weights)
            self._publish_weights(record.iteration)
        status = IrlStatus(iteration=record.iteration, step_accepted=record.accepted,
                           alpha=float(record.alpha), m1=float(record.m1), m2=float(record.m2),
                           window_size=record.n_samples,
                           demonstrations=learner.n_demonstrations,
                           converged=learner.converged, finished=learner.done,
                           message=learner.message,
                           wall_time_s=float(record.wall_time_s))
        status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(status)
        self.get_logger().info(
            f'iteration {record.iteration}: accepted={record.accepted} alpha={record.alpha:.3g} '
            f'feature distance={record.feature_distance:.3g} cost gap={record.cost_gap:.3g} '
            f'({record.wall_time_s * 1e3:.0f} ms){" - " + learner.message if learner.done else ""}')

    def _publish_weights(self, iteration: int) -> None:
        msg = conversions.weights_to_msg(self._learner.feature_names, self._learner.weights,
                                         iteration=iteration, source=CostWeights.SOURCE_IRL,
                                         stamp=self.get_clock().now().to_msg())
        self._weights_pub.publish(msg)

    def destroy_node(self) -> None:
        self._stop.set()
        if self._worker.is_alive():
            self._worker.join(timeout=5.0)
        super().destroy_node()


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(
        prog='irl_node', description='Learn cost weights from demonstrations with MO-IRL. '
        'Parameters (ROS): task, state_dir, seed, oc_max_iter, oc_tol, demonstration_topic, '
        'moirl.<option> for every MO-IRL option; pass them with --ros-args -p NAME:=VALUE or '
        '--params-file FILE.')
    parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = None
    try:
        node = IrlNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
