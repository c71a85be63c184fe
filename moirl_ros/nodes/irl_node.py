"""irl_node: learns cost weights from demonstrations with MO-IRL, online.

Subscribes ``/moirl/demonstration`` (moirl_msgs/Demonstration); publishes ``/moirl/weights``
(moirl_msgs/CostWeights, transient_local: a late-joining MPC gets the latest weights) after every
accepted step and ``/moirl/irl_status`` (moirl_msgs/IrlStatus) after every iteration. Learning
runs in a worker thread that owns the learner; callbacks only enqueue, so the node stays
responsive. Every accepted step writes the weights and demonstrations to ``state_dir``, which is
reloaded at start: a killed node resumes where it was.

Every weight vector published is a version (CostWeights.version 1, 2, ...; each also on
``/moirl/weight_versions``, the kept history for a late joiner); ``~/undo`` makes the one
before the current one current again. With ``auto_learn`` false a demonstration waits for
``~/learn``.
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
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time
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
#: Every weight version published, for a page that shows the history (a late joiner gets
#: the kept ones).
VERSIONS_TOPIC = '/moirl/weight_versions'


def versions_qos(depth: int) -> QoSProfile:
    """Return the QoS of VERSIONS_TOPIC: reliable, transient_local, ``depth`` (max_versions)."""
    return QoSProfile(depth=depth, history=QoSHistoryPolicy.KEEP_LAST,
                      reliability=QoSReliabilityPolicy.RELIABLE,
                      durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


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
    'auto_learn': (True, 'learn from each demonstration when it arrives; false keeps it '
                         '(checked, saved) until ~/learn'),
    'max_versions': (200, 'weight versions kept for ~/undo (in memory, in state_dir and on '
                          '/moirl/weight_versions); the oldest go first'),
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
            {'/moirl/weights': CostWeights, '/moirl/irl_status': IrlStatus,
             VERSIONS_TOPIC: CostWeights})
        self._auto_learn = p['auto_learn']
        self._max_versions = p['max_versions']
        check_parameter('max_versions', self._max_versions, self._max_versions >= 2, '>= 2')
        state_dir = p['state_dir']
        self._state = LearningState(state_dir) if state_dir else None

        self._create_publishers()
        self.create_subscription(Demonstration, p['demonstration_topic'],
                                 self._on_demonstration, DEMONSTRATION_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/learn', self._on_learn)
        self.create_service(Trigger, '~/undo', self._on_undo)

        self._inbox: queue.Queue = queue.Queue()
        # time.monotonic() of what started the latest learning (a demonstration's arrival,
        # ~/learn; None: restored), what it was, and whether weights learned since were
        # published yet: the latency in the log.
        self._arrived: float | None = None
        self._arrival_what = 'the demonstration arrived'
        self._first_published = False
        self._stop = threading.Event()
        self._seed = p['seed']
        self._n_saved = 0
        self._forget_versions()
        resumed = self._resume() if self._state is not None else None
        try:  # the learner checks min_knots, max_knots and seed
            self._learning = self._new_learning(resumed)
        except InvalidOptionsError as exc:
            raise parameter_error(exc) from exc
        self._worker = threading.Thread(target=self._work, name='moirl-worker', daemon=True)
        self._worker.start()
        self.get_logger().info(
            f'task {self._task_name!r}: learning from demonstrations on '
            f"{p['demonstration_topic']}"
            + ('' if self._auto_learn else ' when ~/learn is called (auto_learn false)')
            + f'; weights on /moirl/weights (every version also on {VERSIONS_TOPIC}), '
            'progress on /moirl/irl_status; '
            + (f'state kept in {self._state.root}' if self._state is not None
               else 'no state_dir: nothing is kept across a restart'))

    def _create_publishers(self) -> None:
        self._weights_pub = self.create_publisher(CostWeights, '/moirl/weights', WEIGHTS_QOS)
        self._status_pub = self.create_publisher(IrlStatus, '/moirl/irl_status', STATUS_QOS)
        self._versions_pub = self.create_publisher(
            CostWeights, VERSIONS_TOPIC, versions_qos(self._max_versions))

    def _forget_versions(self) -> None:
        """No weights yet: no version, no learning run (start, ~/reset)."""
        # Iterations are numbered on across learners and restarts (a learner counts from 1):
        # published, saved and logged iteration = base + the learner's.
        self._iteration_base = 0
        self._last_iteration = 0  # the latest iteration run (0: none)
        # Every weight vector published, oldest first (at most max_versions): dicts of the
        # layout of LearningState; the current one's number (0: none yet).
        self._versions: list[dict] = []
        self._version = 0
        self._feature_names: list[str] = []
        self._run_demo_id = ''  # the demonstration that started the latest learning
        # Weights an undo restored: the next learning starts over from them.
        self._held: np.ndarray | None = None

    # ------------------------------------------------------------------ callbacks: enqueue only
    def _on_demonstration(self, msg: Demonstration) -> None:
        self._inbox.put(('demonstration', msg, time.monotonic()))

    def _ask_worker(self, kind: str, response, what: str):
        """Have the worker answer a Trigger request between two iterations."""
        answer = {'done': threading.Event()}
        self._inbox.put((kind, answer, time.monotonic()))
        if answer['done'].wait(timeout=30.0):
            response.success, response.message = answer['success'], answer['message']
        else:
            response.success = False
            response.message = (f'{what} timed out: the learner did not answer within 30 s; '
                                'the request may still take effect')
        return response

    def _on_reset(self, request, response):
        return self._ask_worker('reset', response, 'reset')

    def _on_learn(self, request, response):
        return self._ask_worker('learn', response, 'learn')

    def _on_undo(self, request, response):
        return self._ask_worker('undo', response, 'undo')

    # ------------------------------------------------------------------ worker
    def _resume(self) -> np.ndarray | None:
        """Publish the saved weights and versions and queue the saved demonstrations.

        Returns the saved weights (or None).
        """
        saved = self._state.load_demonstrations()
        record = self._state.load_weights()
        learned = int(record.get('demonstrations', 0)) if record else 0
        for index, raw in enumerate(saved):
            # The first `learned` were learned from; later ones wait for ~/learn, unless
            # every demonstration is learned from on arrival.
            self._inbox.put(('restored', (deserialize_message(raw, Demonstration),
                                          self._auto_learn or index < learned), None))
        self._n_saved = len(saved)
        finished = record.get('finished') if record else None
        if finished and (learned == len(saved) or not self._auto_learn):
            # Learning over exactly these demonstrations had stopped. Running it again would
            # restart the step acceptance on a sample that already fits, where shrinking every
            # weight alike passes it, changes no solution and drifts the weights towards 0.
            self._inbox.put(('resumed', (finished, learned), None))
        if saved or record:
            self.get_logger().info(
                f'resuming from {self._state.root}: {len(saved)} demonstration(s), '
                + (f'weights of iteration {record["iteration"]}' if record else 'no weights')
                + (f', learning had finished ({finished})' if finished else '')
                + (f'; current version {record["version"]}, {len(record["versions"])} '
                   'version(s) kept' if record else ''))
        else:
            self.get_logger().info(f'state_dir {self._state.root} holds nothing yet: '
                                   'starting afresh, saving demonstrations and weights there')
        if record is None:
            return None
        self._versions = [dict(v) for v in record['versions']][-self._max_versions:]
        self._version = int(record['version'])
        if self._current() is None:  # max_versions is smaller now: keep the current one
            self._versions = [dict(v) for v in record['versions']
                              if int(v['version']) == self._version]
        self._feature_names = list(record['feature_names'])
        self._run_demo_id = record['demonstration_id']
        self._iteration_base = self._last_iteration = int(
            record.get('last_iteration', record['iteration']))
        for entry in self._versions:  # the history, for a page that joins later
            self._versions_pub.publish(self._version_msg(entry, stamp_ns=entry['stamp_ns']))
        self._publish_current()
        # A weight at exactly 0 never grows back under multiplicative steps: keep it tiny.
        return np.maximum(np.asarray(record['values'], dtype=float), 1e-12)

    def _learn_on_options(self) -> MoIrlOptions:
        """Return the options for learning on from fitted weights."""
        # Resumed from fitted weights, eq. 'm1' accepts steps that only shrink every
        # weight (see MoIrlOptions.relative_m1): learning on from them, over a new
        # demonstration, drifted the weights towards 0.
        return self._options.replace(relative_m1=True)

    def _new_learning(self, weights0=None) -> DemonstrationLearner:
        options = self._options if weights0 is None else self._learn_on_options()
        return DemonstrationLearner(task=self._task_name, options=options,
                                    seed=self._seed, oc_max_iter=self._oc_max_iter,
                                    oc_tol=self._oc_tol, weights0=weights0,
                                    min_knots=self._min_knots, max_knots=self._max_knots)

    def _add(self, msg: Demonstration, arrived: float | None, *, learn: bool) -> None:
        """Take one demonstration: learn from it now (``learn``) or keep it for ~/learn."""
        try:
            trajectory = self._learning.add(msg, learn=False)
        except MoirlError as exc:
            self.get_logger().error(f'demonstration {msg.id!r} rejected: {exc}')
            return
        if trajectory is None:
            return  # a transient_local replay of one we already have
        if self._state is not None and arrived is not None:
            self._state.save_demonstration(self._n_saved, msg.id, serialize_message(msg))
            self._n_saved += 1
        knots = f'{trajectory.horizon + 1} knots'
        since = ('' if arrived is None else
                 f', {(time.monotonic() - arrived) * 1e3:.0f} ms since it arrived')
        if not learn:
            waiting = self._learning.pending_ids
            self.get_logger().info(
                ('restored ' if arrived is None else '')
                + f'demonstration {msg.id!r}: {knots}, kept: learning waits for ~/learn '
                f'({len(waiting)} demonstration(s) waiting, '
                f'{self._learning.n_learned} learned from)')
            return
        problem_s = self._learning.add_timing.problem_s
        started = time.perf_counter()
        if arrived is None:
            # Restored: learning over it goes on as it was (from the saved weights).
            self._reject(self._learning.learn_pending())
        else:
            self._start_learning(msg.id, arrived, 'the demonstration arrived')
        if msg.id not in self._learning.seen_ids:
            return  # the learner refused it (logged)
        self.get_logger().info(
            ('restored ' if arrived is None else '')
            + f'demonstration {msg.id!r}: {knots}, learning from '
            f'{self._learning.learner.n_demonstrations} demonstration(s) (problem '
            f'{problem_s * 1e3:.0f} ms, first solve {(time.perf_counter() - started) * 1e3:.0f}'
            f' ms{since})')

    def _reject(self, failures) -> None:
        for demo_id, exc in failures:
            self.get_logger().error(f'demonstration {demo_id!r} rejected: {exc}')

    def _start_learning(self, demo_id: str, arrived: float, what: str) -> None:
        """Learn over every demonstration, the kept ones too, with a fresh max_iter budget.

        From the weights an undo restored, else on from the current ones.
        """
        learning = self._learning
        if self._held is not None or not (learning.pending_ids or learning.busy):
            # A new learner: after an undo, or over the same demonstrations again.
            current = self._current()
            weights = (self._held if self._held is not None else np.maximum(
                current['values'] if current is not None else learning.learner.weights, 1e-12))
            self._iteration_base = self._last_iteration
            self._reject(learning.start_over(weights, options=self._learn_on_options()))
        else:
            self._reject(learning.learn_pending())
        self._held = None
        self._run_demo_id = demo_id
        self._arrived, self._arrival_what = arrived, what
        self._first_published = False

    def _learn(self) -> tuple[bool, str]:
        """~/learn: start learning over every demonstration received."""
        learning = self._learning
        if learning.busy:
            return False, (f'learning is already running (iteration {self._last_iteration}, '
                           f'{learning.learner.n_demonstrations} demonstration(s)): it stops '
                           'by itself; ~/undo stops it')
        if not (learning.n_learned or learning.pending_ids):
            return False, 'no demonstration to learn from yet'
        new = learning.pending_ids
        self._start_learning(new[-1] if new else '', time.monotonic(), '~/learn was called')
        if not learning.busy:
            return False, 'every demonstration was refused by the learner (see the log)'
        n = learning.learner.n_demonstrations
        start = (f'version {self._version}' if self._version else 'the initial weights')
        message = (f'learning over {n} demonstration(s) ({len(new)} new) from {start}')
        self.get_logger().info(f'~/learn: {message}')
        return True, message

    def _undo(self) -> tuple[bool, str]:
        """~/undo: make the version before the current one current again."""
        current = self._current()
        if current is None:
            return False, 'no weights yet: nothing to undo'
        parent = int(current['parent'])
        if parent == 0:
            return False, (f'version {self._version} is the first: there is no earlier '
                           'version to go back to')
        previous = self._find(parent)
        if previous is None:
            return False, (f'version {parent}, the one before version {self._version}, is no '
                           f'longer kept (the last {self._max_versions} are)')
        learning = self._learning
        # Learning that runs stops: it would publish weights on from the undone ones.
        running = learning.busy
        undone = self._version
        message = (f'undo: version {parent} restored (weights of iteration '
                   f'{previous["iteration"]}) instead of version {undone}'
                   + ('; the learning that ran stopped' if running else '')
                   + '; learning waits for a new demonstration or ~/learn, which learn on '
                   'from it')
        if learning.learner is not None:
            learning.learner.stop(message)
        self._version = parent
        self._held = np.maximum(np.asarray(previous['values'], dtype=float), 1e-12)
        self._save(finished=message)
        self._publish_current()
        self._publish_status(finished=True, message=message)
        self.get_logger().info(message)
        return True, message

    def _resumed(self, finished: str, learned: int) -> None:
        """After the saved demonstrations: leave learning that had finished over them be."""
        learner = self._learning.learner
        if learner is None or learner.n_demonstrations != learned:
            return  # some were rejected (other limits now): learn over the ones taken
        learner.stop(f'{finished} (before the restart)')
        # A monitor that joins now learns that learning is over (no iteration will say it).
        self._publish_status(finished=True, message=learner.message)
        self.get_logger().info(f'learning had finished before the restart ({finished}); '
                               'waiting for a new demonstration')

    def _publish_status(self, *, finished: bool, message: str) -> None:
        """Publish an IrlStatus of no iteration: learning stopped from outside (restart, undo)."""
        status = IrlStatus(iteration=self._last_iteration, step_accepted=False, alpha=0.0,
                           m1=math.nan, m2=math.nan, cost_gap=math.nan, window_size=0,
                           demonstrations=self._learning.n_learned, converged=False,
                           finished=finished, message=message, wall_time_s=0.0)
        status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(status)

    def _reset(self) -> None:
        self._learning = self._new_learning()
        self._n_saved = 0
        self._forget_versions()
        if self._state is not None:
            self._state.clear()
        # New publishers: the old ones' transient_local history would hand the forgotten
        # weights, versions and curve to every late joiner.
        self.destroy_publisher(self._weights_pub)
        self.destroy_publisher(self._status_pub)
        self.destroy_publisher(self._versions_pub)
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
                if kind in ('reset', 'learn', 'undo'):
                    if kind == 'reset':
                        self._reset()
                        answer = (True, 'learner reset')
                    else:
                        answer = self._learn() if kind == 'learn' else self._undo()
                    payload['success'], payload['message'] = answer
                    payload['done'].set()
                elif kind == 'resumed':
                    self._resumed(*payload)
                elif kind == 'restored':
                    self._add(payload[0], None, learn=payload[1])
                else:
                    self._add(payload, arrived, learn=self._auto_learn)
            except Exception as exc:  # noqa: BLE001 - a bug must not end learning silently
                self.get_logger().error(f'{kind} failed, the node goes on without it: '
                                        f'{type(exc).__name__}: {exc}')
                if isinstance(payload, dict) and not payload['done'].is_set():
                    payload['success'] = False
                    payload['message'] = f'{kind} failed: {type(exc).__name__}: {exc}'
                    payload['done'].set()

    def _iterate(self) -> None:
        learner = self._learning.learner
        try:
            record = learner.step()
        except MoirlError as exc:
            self.get_logger().error(f'MO-IRL iteration failed, learning stops until the next '
                                    f'demonstration: {exc}')
            learner.stop(f'iteration failed: {exc}')
            return
        iteration = self._last_iteration = self._iteration_base + record.iteration
        if record.accepted:
            self._new_version(iteration)
        if record.accepted or learner.done:
            self._save(finished=learner.message if learner.done else None)
        if record.accepted:
            # After the save (~4 ms): weights a subscriber got survive a kill -9.
            self._publish_current()
            self._versions_pub.publish(self._version_msg(self._current()))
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
                     f'{(time.monotonic() - self._arrived) * 1e3:.0f} ms after '
                     f'{self._arrival_what}')
        self._first_published |= record.accepted
        self.get_logger().info(
            f'iteration {iteration}: accepted={record.accepted} alpha={record.alpha:.3g} '
            f'feature distance={record.feature_distance:.3g} cost gap={record.cost_gap:.3g} '
            f'({record.wall_time_s * 1e3:.0f} ms{since})'
            + (f' - stopped by the {STOP_TEST_NAMES[learner.stop_test]}: {learner.message}'
               if learner.done else ''))

    # ------------------------------------------------------------------ versions
    def _find(self, version: int) -> dict | None:
        return next((v for v in self._versions if int(v['version']) == version), None)

    def _current(self) -> dict | None:
        """Return the current version's record, None before any."""
        return self._find(self._version) if self._version else None

    def _new_version(self, iteration: int) -> None:
        """Make the learner's weights the next version, the current one its parent."""
        learner = self._learning.learner
        self._feature_names = list(learner.feature_names)
        number = max((int(v['version']) for v in self._versions), default=0) + 1
        self._versions.append({
            'version': number, 'parent': self._version, 'iteration': iteration,
            'values': [float(w) for w in learner.weights],
            'duration_s': float(self._learning.duration_s),
            'demonstrations': learner.n_demonstrations,
            'demonstration_id': self._run_demo_id,
            'stamp_ns': self.get_clock().now().nanoseconds})
        # The oldest go; the current one is the newest.
        del self._versions[:-self._max_versions]
        self._version = number

    def _version_msg(self, entry: dict, *, stamp_ns: int | None = None) -> CostWeights:
        """Return the CostWeights of a version, stamped when it was made (or ``stamp_ns``)."""
        stamp = Time(nanoseconds=entry['stamp_ns'] if stamp_ns is None else stamp_ns)
        return conversions.weights_to_msg(
            self._feature_names, entry['values'], iteration=int(entry['iteration']),
            source=CostWeights.SOURCE_IRL, stamp=stamp.to_msg(),
            duration_s=float(entry['duration_s']), version=int(entry['version']),
            demonstration_id=entry['demonstration_id'])

    def _publish_current(self) -> None:
        """Publish the current version on /moirl/weights, stamped now."""
        self._weights_pub.publish(self._version_msg(
            self._current(), stamp_ns=self.get_clock().now().nanoseconds))

    def _save(self, *, finished: str | None) -> None:
        """Persist the current version, the kept ones and how far learning got."""
        current = self._current()
        if self._state is None or current is None:
            return
        self._state.save_weights(
            iteration=int(current['iteration']), last_iteration=self._last_iteration,
            feature_names=self._feature_names, values=current['values'],
            duration_s=float(current['duration_s']), demonstrations=self._learning.n_learned,
            finished=finished, version=self._version, versions=self._versions,
            demonstration_id=self._run_demo_id)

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
