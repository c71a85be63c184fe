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
import math
import queue
import sys
import threading
import time

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus
from moirl_ros import conversions
from moirl_ros.core.demo import DEFAULT_MIN_KNOTS, MAX_KNOTS
from moirl_ros.core.errors import InvalidOptionsError, MoirlError
from moirl_ros.core.irl.moirl import MoIrlOptions
from moirl_ros.core.tasks import check_arm_task, get_task
from moirl_ros.learning import DemonstrationLearner
from moirl_ros.learning_state import LearningState
from moirl_ros.nodes.parameters import (check_parameter, check_positive,
                                        check_topic_parameter, check_topic_types,
                                        declare_parameters, parameter_error)
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS
from moirl_ros.nodes.runner import run_node
import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from std_srvs.srv import Trigger

#: ROS parameter stand-ins for an unset (None) MO-IRL option, by its annotated type: a
#: numeric option <= 0 or an empty string means unset.
UNSET = {'int': 0, 'float': 0.0, 'str': ''}


def _base_type(annotation: str) -> str:
    """'float | None' -> 'float' (the options module uses postponed annotations)."""
    names = [t.strip() for t in str(annotation).split('|') if t.strip() != 'None']
    if len(names) != 1 or names[0] not in ('int', 'float', 'str', 'bool'):
        raise TypeError(f'MO-IRL option type {annotation!r} has no ROS parameter type')
    return names[0]


#: How the log names each MoIrl.stop_test.
STOP_TEST_NAMES = {'cost_gap': 'cost-gap test', 'feature_distance': 'feature-distance test',
                   'weight_change': 'weight-change test', 'several': 'convergence tests',
                   'stall': 'stall test', 'no_step': 'step acceptance', 'cap': 'iteration cap',
                   'stopped': 'node', '': 'learner'}

#: The latest weights are state: a late joiner needs them.
WEIGHTS_QOS = LATCHED


def option_parameters(defaults: MoIrlOptions) -> dict[str, object]:
    """ROS parameter defaults ('moirl.<field>') for every MO-IRL option."""
    params = {}
    for field in dataclasses.fields(MoIrlOptions):
        value = getattr(defaults, field.name)
        kind = _base_type(field.type)
        if value is None:
            value = UNSET[kind]
        elif kind == 'float':
            value = float(value)  # a ROS double parameter even when the default is 1
        params[f'moirl.{field.name}'] = value
    return params


def _as_parameter(field: str | None, requirement: str | None) -> str | None:
    """Return a MoIrlOptions requirement as its parameter is written: None is unset."""
    if field is None or requirement is None or 'None' not in requirement:
        return requirement
    kinds = {f.name: _base_type(f.type) for f in dataclasses.fields(MoIrlOptions)}
    if kinds.get(field) == 'str':
        return requirement.replace('None', "'' (unset)")
    # A number <= 0 is read as None (options_from_parameters): only NaN is left to fail.
    bound = requirement.replace(' or None', '').replace('None or ', '')
    return f'a finite number ({bound}; a value <= 0 unsets it)'


def options_from_parameters(values: dict[str, object]) -> MoIrlOptions:
    """Return MoIrlOptions from 'moirl.<field>' parameter values.

    They are typed as option_parameters' defaults (declare_parameters does); validated by
    MoIrlOptions.
    """
    types = {f.name: f.type for f in dataclasses.fields(MoIrlOptions)}
    kwargs = {}
    for name, value in values.items():
        field = name.removeprefix('moirl.')
        optional = 'None' in str(types[field])
        if optional and (value == '' or (not isinstance(value, (str, bool)) and value <= 0)):
            value = None
        kwargs[field] = value
    return MoIrlOptions(**kwargs)


TASK_PARAMETER = {
    'task': ('kuka', 'arm task whose features and MO-IRL defaults are used (kuka, '
                     'kuka_changed)'),
}
#: name -> (default, description), besides the task and the moirl.<option> parameters.
PARAMETERS = {
    'state_dir': ('', "directory for weights and demonstrations; '' keeps nothing"),
    'seed': (0, 'seed of the learner (the same seed learns the same weights)'),
    'oc_max_iter': (100, 'SQP iteration cap of each OC solve'),
    'oc_tol': (1e-4, 'SQP tolerance of each OC solve, per unit of max(w)'),
    'demonstration_topic': ('/moirl/demonstration', 'moirl_msgs/Demonstration topic'),
    'min_knots': (DEFAULT_MIN_KNOTS, 'fewest knots a demonstration may have; a shorter one '
                                     'is rejected'),
    'max_knots': (MAX_KNOTS, 'most knots a demonstration may have; a longer one is rejected '
                             '(its problem is kept while learning: about 0.34 MB a knot on '
                             'the Kuka)'),
}


class IrlNode(Node):
    """MO-IRL over topics; one learner over all demonstrations received so far."""

    def __init__(self) -> None:
        super().__init__('irl_node')
        # The task comes first: its MO-IRL preset gives the moirl.* defaults.
        self._task_name = declare_parameters(self, TASK_PARAMETER)['task']
        check_arm_task(self._task_name, what='parameter task')
        self._defaults = get_task(self._task_name).irl_options()
        p = declare_parameters(self, PARAMETERS)
        moirl = declare_parameters(self, {
            name: (value, f'MO-IRL option {name.removeprefix("moirl.")} (MoIrlOptions; '
                          "a value <= 0 or '' unsets an optional one)")
            for name, value in option_parameters(self._defaults).items()})
        try:
            self._options = options_from_parameters(moirl)
        except InvalidOptionsError as exc:
            raise parameter_error(exc, prefix='moirl.',
                                  requirement=_as_parameter(exc.option, exc.requirement)) from exc
        except (MoirlError, TypeError) as exc:
            raise InvalidOptionsError(f'irl_node: invalid MO-IRL parameter: {exc}') from exc
        self._oc_max_iter = p['oc_max_iter']
        self._oc_tol = p['oc_tol']
        check_parameter('oc_max_iter', self._oc_max_iter, self._oc_max_iter >= 1, '>= 1')
        check_positive('oc_tol', self._oc_tol)
        # Checked by the learner, built below (min_knots, max_knots, seed).
        self._min_knots = p['min_knots']
        self._max_knots = p['max_knots']
        check_topic_parameter('demonstration_topic', p['demonstration_topic'])
        check_topic_types(
            self, {'demonstration_topic': (p['demonstration_topic'], Demonstration)},
            {'/moirl/weights': CostWeights, '/moirl/irl_status': IrlStatus})
        state_dir = p['state_dir']
        self._state = LearningState(state_dir) if state_dir else None

        self._create_publishers()
        self.create_subscription(Demonstration, p['demonstration_topic'],
                                 self._on_demonstration, DEMONSTRATION_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)

        self._inbox: queue.Queue = queue.Queue()
        # time.monotonic() of the latest demonstration's arrival (None: restored), and
        # whether weights learned from it were published yet: the latency in the log.
        self._arrived: float | None = None
        self._first_published = False
        self._stop = threading.Event()
        self._seed = p['seed']
        self._n_saved = 0
        # Iterations are numbered on from the saved ones after a restart (the learner counts
        # from 1): published, saved and logged iteration = base + the learner's.
        self._iteration_base = 0
        # The iteration of the weights held (the latest accepted one), None before any.
        self._weights_iteration: int | None = None
        resumed = self._resume() if self._state is not None else None
        try:  # the learner checks min_knots, max_knots and seed
            self._learning = self._new_learning(resumed)
        except InvalidOptionsError as exc:
            raise parameter_error(exc) from exc
        self._worker = threading.Thread(target=self._work, name='moirl-worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'task {self._task_name!r}: learning from demonstrations on '
            f"{p['demonstration_topic']}; weights on /moirl/weights, progress on "
            '/moirl/irl_status; '
            + (f'state kept in {self._state.root}' if self._state is not None
               else 'no state_dir: nothing is kept across a restart'))

    def _create_publishers(self) -> None:
        self._weights_pub = self.create_publisher(CostWeights, '/moirl/weights', WEIGHTS_QOS)
        self._status_pub = self.create_publisher(IrlStatus, '/moirl/irl_status', STATUS_QOS)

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
    def _resume(self) -> np.ndarray | None:
        """Publish the saved weights and queue the saved demonstrations.

        Returns the saved weights (or None).
        """
        saved = self._state.load_demonstrations()
        record = self._state.load_weights()
        for raw in saved:
            self._inbox.put(('demonstration', deserialize_message(raw, Demonstration), None))
        self._n_saved = len(saved)
        finished = record.get('finished') if record else None
        if finished and record.get('demonstrations') == len(saved):
            # Learning over exactly these demonstrations had stopped. Running it again would
            # restart the step acceptance on a sample that already fits, where shrinking every
            # weight alike passes it, changes no solution and drifts the weights towards 0.
            self._inbox.put(('resumed', finished, None))
        if saved or record:
            self.get_logger().info(
                f'resuming from {self._state.root}: {len(saved)} demonstration(s), '
                + (f'weights of iteration {record["iteration"]}' if record else 'no weights')
                + (f', learning had finished ({finished})' if finished else ''))
        else:
            self.get_logger().info(f'state_dir {self._state.root} holds nothing yet: '
                                   'starting afresh, saving demonstrations and weights there')
        if record is None:
            return None
        self._weights_iteration = int(record['iteration'])
        self._iteration_base = int(record.get('last_iteration', self._weights_iteration))
        self._weights_pub.publish(conversions.weights_to_msg(
            record['feature_names'], record['values'], iteration=self._weights_iteration,
            source=CostWeights.SOURCE_IRL, stamp=self.get_clock().now().to_msg(),
            duration_s=record.get('duration_s', 0.0)))
        # A weight at exactly 0 never grows back under multiplicative steps: keep it tiny.
        return np.maximum(np.asarray(record['values'], dtype=float), 1e-12)

    def _new_learning(self, weights0=None) -> DemonstrationLearner:
        options = self._options
        if weights0 is not None and not options.relative_m1:
            # Resumed from fitted weights, eq. 'm1' accepts steps that only shrink every
            # weight (see MoIrlOptions.relative_m1): learning on from them, over a new
            # demonstration, drifted the weights towards 0.
            options = options.replace(relative_m1=True)
        return DemonstrationLearner(task=self._task_name, options=options,
                                    seed=self._seed, oc_max_iter=self._oc_max_iter,
                                    oc_tol=self._oc_tol, weights0=weights0,
                                    min_knots=self._min_knots, max_knots=self._max_knots)

    def _add(self, msg: Demonstration, arrived: float | None) -> None:
        try:
            trajectory = self._learning.add(msg)
        except MoirlError as exc:
            self.get_logger().error(f'demonstration {msg.id!r} rejected: {exc}')
            return
        if trajectory is None:
            return  # a transient_local replay of one we already learn from
        if self._state is not None and arrived is not None:
            self._state.save_demonstration(self._n_saved, msg.id, serialize_message(msg))
            self._n_saved += 1
        self._arrived = arrived
        self._first_published = False
        timing = self._learning.add_timing
        self.get_logger().info(
            ('restored ' if arrived is None else '')
            + f'demonstration {msg.id!r}: {trajectory.horizon + 1} knots, learning from '
            f'{self._learning.learner.n_demonstrations} demonstration(s) (problem '
            f'{timing.problem_s * 1e3:.0f} ms, first solve {timing.first_solve_s * 1e3:.0f} ms'
            + ('' if arrived is None else
               f', {(time.monotonic() - arrived) * 1e3:.0f} ms since it arrived') + ')')

    def _resumed(self, finished: str) -> None:
        """After the saved demonstrations: leave learning that had finished over them be."""
        learner = self._learning.learner
        if learner is None or learner.n_demonstrations != self._n_saved:
            return  # some were rejected (other limits now): learn over the ones taken
        learner.stop(f'{finished} (before the restart)')
        # A monitor that joins now learns that learning is over (no iteration will say it).
        status = IrlStatus(iteration=self._iteration_base, step_accepted=False, alpha=0.0,
                           m1=math.nan, m2=math.nan, cost_gap=math.nan, window_size=0,
                           demonstrations=learner.n_demonstrations, converged=False,
                           finished=True, message=learner.message, wall_time_s=0.0)
        status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(status)
        self.get_logger().info(f'learning had finished before the restart ({finished}); '
                               'waiting for a new demonstration')

    def _reset(self) -> None:
        self._learning = self._new_learning()
        self._n_saved = 0
        self._iteration_base = 0
        self._weights_iteration = None
        if self._state is not None:
            self._state.clear()
        # New publishers: the old ones' transient_local history would hand the forgotten
        # weights and curve to every late joiner.
        self.destroy_publisher(self._weights_pub)
        self.destroy_publisher(self._status_pub)
        self._create_publishers()
        self.get_logger().info('learner reset: weights and demonstrations forgotten')

    def _work(self) -> None:
        while not self._stop.is_set():
            busy = self._learning.busy
            try:
                kind, payload, arrived = self._inbox.get(timeout=0.0 if busy else 0.2)
            except queue.Empty:
                if busy:
                    self._iterate()
                continue
            try:
                if kind == 'reset':
                    self._reset()
                    payload.set()
                elif kind == 'resumed':
                    self._resumed(payload)
                else:
                    self._add(payload, arrived)
            except Exception as exc:  # noqa: BLE001 - a bug must not end learning silently
                self.get_logger().error(f'{kind} failed, the node goes on without it: '
                                        f'{type(exc).__name__}: {exc}')

    def _iterate(self) -> None:
        learner = self._learning.learner
        try:
            record = learner.step()
        except MoirlError as exc:
            self.get_logger().error(f'MO-IRL iteration failed, learning stops until the next '
                                    f'demonstration: {exc}')
            learner.stop(f'iteration failed: {exc}')
            return
        iteration = self._iteration_base + record.iteration
        if record.accepted:
            self._weights_iteration = iteration
        if (self._state is not None and self._weights_iteration is not None
                and (record.accepted or learner.done)):
            self._state.save_weights(
                iteration=self._weights_iteration, last_iteration=iteration,
                feature_names=learner.feature_names, values=learner.weights,
                duration_s=self._learning.duration_s,
                demonstrations=learner.n_demonstrations,
                finished=learner.message if learner.done else None)
        if record.accepted:
            # After the save (~4 ms): weights a subscriber got survive a kill -9.
            self._publish_weights(iteration)
        status = IrlStatus(iteration=iteration, step_accepted=record.accepted,
                           alpha=float(record.alpha), m1=float(record.m1), m2=float(record.m2),
                           cost_gap=float(record.cost_gap),
                           window_size=record.n_samples,
                           demonstrations=learner.n_demonstrations,
                           converged=learner.converged, finished=learner.done,
                           message=learner.message,
                           wall_time_s=float(record.wall_time_s))
        status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(status)
        since = ''
        if self._arrived is not None and (learner.done or (
                record.accepted and not self._first_published)):
            since = (f', {"last" if learner.done else "first"} weights '
                     f'{(time.monotonic() - self._arrived) * 1e3:.0f} ms after the '
                     'demonstration arrived')
        self._first_published |= record.accepted
        self.get_logger().info(
            f'iteration {iteration}: accepted={record.accepted} alpha={record.alpha:.3g} '
            f'feature distance={record.feature_distance:.3g} cost gap={record.cost_gap:.3g} '
            f'({record.wall_time_s * 1e3:.0f} ms{since})'
            + (f' - stopped by the {STOP_TEST_NAMES[learner.stop_test]}: {learner.message}'
               if learner.done else ''))

    def _publish_weights(self, iteration: int) -> None:
        learner = self._learning.learner
        msg = conversions.weights_to_msg(learner.feature_names, learner.weights,
                                         iteration=iteration, source=CostWeights.SOURCE_IRL,
                                         stamp=self.get_clock().now().to_msg(),
                                         duration_s=self._learning.duration_s)
        self._weights_pub.publish(msg)

    def destroy_node(self) -> None:
        self._stop.set()
        if self._worker.is_alive():
            self._worker.join(timeout=5.0)
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """Run the node until Ctrl-C; returns the exit status (2 for invalid parameters)."""
    parser = argparse.ArgumentParser(
        prog='irl_node', description='Learn cost weights from demonstrations with MO-IRL. '
        f'Parameters (ROS, read at start): {", ".join([*TASK_PARAMETER, *PARAMETERS])}, '
        'moirl.<option> for every MO-IRL option; pass them with --ros-args -p NAME:=VALUE or '
        '--params-file FILE.')
    return run_node(IrlNode, parser, argv)


if __name__ == '__main__':
    sys.exit(main())
