"""irl_node as a real process over real DDS.

Online learning, late joiners, kill -9 and resume, bad input, ~/reset, command line.

One irl_node (module fixture) serves the learning, late-joiner, bad-input and reset tests; the
kill -9 test runs its own, remapped to /kill/* so the two never hear each other.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, STATUS_QOS
from moirl_ros.nodes.qos import LATCHED as WEIGHTS_QOS
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
from std_srvs.srv import Trigger

IRL_NODE = os.path.join(os.path.dirname(sys.executable), 'irl_node')
#: One MO-IRL run on the Kuka demonstration: ~15 iterations of ~0.2 s, slower under load.
LEARN_TIMEOUT_S = 60.0
#: The module node's max_knots: above the 101 knots of the demonstrations it learns from.
MAX_KNOTS = 150


@pytest.fixture(scope='module')
def task():
    return get_task('kuka')


def demonstration(task, demo_id: str, traj: Trajectory | None = None, joint_names=None):
    return conversions.demonstration_to_msg(
        task.demonstration() if traj is None else traj,
        scene_msg=conversions.scene_to_msg(task.scene),
        joint_names=task.robot.joint_names if joint_names is None else joint_names,
        demo_id=demo_id)


class Teacher:
    """The test's side: publishes demonstrations, records weights and status, calls ~/reset."""

    def __init__(self, name: str, *, prefix: str = '', node_name: str = 'irl_node') -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.prefix = prefix
        self.demo_pub = self.node.create_publisher(
            Demonstration, f'{prefix}/moirl/demonstration', DEMONSTRATION_QOS)
        self.subscribe()
        self.reset_client = self.node.create_client(Trigger, f'/{node_name}/reset')

    def subscribe(self) -> None:
        """(Re)subscribe to weights and status with empty records.

        Samples of an earlier node still queued in old subscriptions (read by nobody since)
        must not count.
        """
        for sub in (getattr(self, 'weights_sub', None), getattr(self, 'status_sub', None)):
            if sub is not None:
                self.node.destroy_subscription(sub)
        self.weights: list[CostWeights] = []
        self.status: list[IrlStatus] = []
        self.weights_sub = self.subscribe_weights(self.weights)
        self.status_sub = self.node.create_subscription(
            IrlStatus, f'{self.prefix}/moirl/irl_status', self.status.append, STATUS_QOS)

    def subscribe_weights(self, into: list):
        return self.node.create_subscription(CostWeights, f'{self.prefix}/moirl/weights',
                                             into.append, WEIGHTS_QOS)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def wait(self, predicate, what: str, timeout: float = LEARN_TIMEOUT_S, proc=None,
             log=None) -> None:
        def check():
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f'irl_node exited ({proc.returncode}) while waiting for '
                                     f'{what}:\n{log.read_text() if log else ""}')
            return predicate()
        wait_for(check, timeout=timeout, what=what, spin=self.spin)

    def wait_for_node(self, proc=None, log=None) -> None:
        self.wait(lambda: (self.demo_pub.get_subscription_count() > 0
                           and self.weights_sub.get_publisher_count() > 0
                           and self.status_sub.get_publisher_count() > 0),
                  'irl_node to match the test topics', timeout=DISCOVERY_TIMEOUT_S + 15,
                  proc=proc, log=log)

    def reset(self) -> Trigger.Response:
        self.wait(self.reset_client.service_is_ready, 'the ~/reset service',
                  timeout=DISCOVERY_TIMEOUT_S)
        future = self.reset_client.call_async(Trigger.Request())
        self.wait(future.done, '~/reset to answer', timeout=40)
        return future.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def irl_argv(*ros_args: str) -> list[str]:
    return [IRL_NODE, '--ros-args', *ros_args]


def restartable_node(tmp_path, name: str):
    """Return (state_dir, argv, Teacher) of an irl_node 'irl_<name>' with a state directory.

    Its topics are under /<name>, away from the module's node.
    """
    state = tmp_path / 'state'
    remaps = ['-r', f'__node:=irl_{name}']
    for topic in ('demonstration', 'weights', 'irl_status'):
        remaps += ['-r', f'/moirl/{topic}:=/{name}/moirl/{topic}']
    argv = irl_argv(*remaps, '-p', f'state_dir:={state}')
    return state, argv, Teacher(f'irl_{name}_teacher', prefix=f'/{name}', node_name=f'irl_{name}')


def log_lines(log) -> list[str]:
    return log.read_text(encoding='utf-8', errors='replace').splitlines()


# ------------------------------------------------------------------------------ command line
def test_help_exits_0_and_an_invalid_parameter_exits_2_naming_it():
    runs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for argv in ([IRL_NODE, '--help'], irl_argv('-p', 'moirl.c1:=2.0'),
                         irl_argv('-p', 'max_knots:=5'), irl_argv('-p', 'task:=pm1'),
                         irl_argv('-p', 'oc_tol:=0.0'))]
    (help_out, help_err), (bad_out, bad_err), (_, knots_err), (_, task_err), (_, tol_err) = [
        p.communicate(timeout=60) for p in runs]
    assert runs[0].returncode == 0, help_err
    assert 'state_dir' in help_out and 'moirl.' in help_out
    assert runs[1].returncode == 2, bad_out + bad_err
    assert 'parameter moirl.c1 must be in (0, 1), got 2.0' in bad_err, bad_err
    assert runs[2].returncode == 2, knots_err
    assert ('irl_node: invalid parameters: parameter max_knots must be >= min_knots (10), '
            'got 5') in knots_err, knots_err
    assert runs[3].returncode == 2, task_err
    assert ("irl_node: invalid parameters: parameter task 'pm1' is a point-mass task with no "
            'robot' in task_err and 'Traceback' not in task_err), task_err
    assert runs[4].returncode == 2, tol_err
    assert 'parameter oc_tol must be a positive number, got 0.0' in tol_err, tol_err


# ------------------------------------------------------------------------------ kill -9
def test_killed_node_resumes_from_saved_weights_and_demonstrations(tmp_path, task):
    """Killed (-9) after the first accepted step, the restarted node carries on from state_dir."""
    state, argv, teacher = restartable_node(tmp_path, 'kill')
    try:
        log1 = tmp_path / 'irl_first.log'
        with process(argv, log_path=log1) as proc:
            teacher.wait_for_node(proc, log1)
            teacher.demo_pub.publish(demonstration(task, 'kill-demo'))
            teacher.wait(lambda: teacher.weights, 'the first accepted step', proc=proc, log=log1)
            assert teacher.weights[0].iteration >= 1
            proc.send_signal(signal.SIGKILL)
            assert proc.wait(timeout=10) == -signal.SIGKILL
        # The demonstration must come back from state_dir, not from this publisher's history.
        teacher.node.destroy_publisher(teacher.demo_pub)
        saved = json.loads((state / 'weights.json').read_text())
        saved_demos = sorted(p.name for p in (state / 'demonstrations').glob('*.cdr'))
        assert saved_demos == ['0000-kill-demo.cdr']
        assert saved['iteration'] >= teacher.weights[0].iteration
        n = saved['iteration']
        print(f'killed after iteration {n} was saved')

        teacher.subscribe()  # what the killed node sent is not the restarted node's
        log2 = tmp_path / 'irl_second.log'
        with process(argv, log_path=log2) as proc:
            # Weights are republished at start, without a new demonstration.
            teacher.wait(lambda: teacher.weights, 'the resumed weights', proc=proc, log=log2)
            first = teacher.weights[0]
            assert first.iteration >= n
            if first.iteration == n:  # nothing learned yet when this subscriber matched
                np.testing.assert_array_equal(first.values, np.maximum(saved['values'], 1e-12))
            assert list(first.feature_names) == saved['feature_names']
            # Learning goes on from there: iterations are numbered on from the saved one.
            teacher.wait(lambda: any(f'iteration {n + 1}: ' in line for line in log_lines(log2)),
                         f'iteration {n + 1} after the restart', proc=proc, log=log2)
            assert proc.poll() is None
        text = log2.read_text()
        assert f'resuming from {state}: 1 demonstration(s), weights of iteration {n}' in text, \
            text
        assert ("restored demonstration 'kill-demo': 101 knots, learning from 1 "
                'demonstration(s)') in text, text
        numbers = [int(k) for k in re.findall(r'\]: iteration (\d+): ', text)]
        assert numbers and min(numbers) == n + 1, text
        assert all(s.iteration > n and s.demonstrations == 1 for s in teacher.status), \
            [(s.iteration, s.demonstrations) for s in teacher.status]
        # The resumed demonstration is not saved a second time.
        assert sorted(p.name for p in (state / 'demonstrations').glob('*.cdr')) == saved_demos
    finally:
        teacher.close()


def test_a_restart_after_finished_learning_keeps_the_weights_until_a_new_demonstration(
        tmp_path, task):
    """Learning that had stopped is not run again over the same demonstrations.

    It used to accept steps that shrink every weight alike, drifting them towards 0. The saved
    weights are published at start, and a new demonstration learns on from them.
    """
    state, argv, teacher = restartable_node(tmp_path, 'done')
    try:
        log1 = tmp_path / 'irl_first.log'
        with process(argv, log_path=log1) as proc:
            teacher.wait_for_node(proc, log1)
            teacher.demo_pub.publish(demonstration(task, 'done-demo'))
            teacher.wait(lambda: teacher.status and teacher.status[-1].finished,
                         'learning to finish', proc=proc, log=log1)
        last = teacher.status[-1]
        saved = json.loads((state / 'weights.json').read_text())
        assert saved['finished'] == last.message and saved['demonstrations'] == 1
        assert saved['last_iteration'] == last.iteration
        assert saved['duration_s'] == pytest.approx(task.duration_s)
        teacher.node.destroy_publisher(teacher.demo_pub)
        teacher.subscribe()

        log2 = tmp_path / 'irl_second.log'
        with process(argv, log_path=log2) as proc:
            teacher.wait(lambda: teacher.weights, 'the saved weights', proc=proc, log=log2)
            first = teacher.weights[0]
            assert first.iteration == saved['iteration']
            assert first.duration_s == pytest.approx(task.duration_s)
            np.testing.assert_array_equal(first.values, saved['values'])
            teacher.wait(lambda: 'learning had finished before the restart' in log2.read_text(),
                         'the node to leave finished learning be', proc=proc, log=log2)
            # One status says so, for a monitor: finished, numbered as the last iteration.
            teacher.wait(lambda: teacher.status, 'the status of the resumed node', proc=proc,
                         log=log2)
            resumed = teacher.status.pop(0)
            assert resumed.finished and not resumed.step_accepted, resumed
            assert resumed.iteration == last.iteration and resumed.demonstrations == 1
            assert resumed.message == f'{last.message} (before the restart)'
            # A new demonstration (the first 0.6 s) learns on, over both, numbered on.
            teacher.demo_pub = teacher.node.create_publisher(
                Demonstration, '/done/moirl/demonstration', DEMONSTRATION_QOS)
            traj = task.demonstration()
            part = Trajectory(xs=traj.xs[:61], us=traj.us[:60], dt=traj.dt)
            teacher.demo_pub.publish(demonstration(task, 'done-second', part))
            teacher.wait(lambda: teacher.status, 'an iteration over the new demonstration',
                         proc=proc, log=log2)
        assert teacher.status[0].iteration == last.iteration + 1
        assert teacher.status[0].demonstrations == 2
        text = log2.read_text()
        assert (f'resuming from {state}: 1 demonstration(s), weights of iteration '
                f"{saved['iteration']}, learning had finished ({last.message})") in text, text
        before_new = text.split("demonstration 'done-second'")[0]
        assert not re.search(r'\]: iteration \d+: ', before_new), text
    finally:
        teacher.close()


# ------------------------------------------------------------------------------ one node
@pytest.fixture(scope='module')
def irl(tmp_path_factory):
    """One irl_node with a state_dir, and the test's Teacher."""
    tmp = tmp_path_factory.mktemp('irl')
    state = tmp / 'state'
    log = tmp / 'irl_node.log'
    teacher = Teacher('irl_teacher')
    teacher.state, teacher.log = state, log
    try:
        with process(irl_argv('-p', f'state_dir:={state}', '-p', 'seed:=0',
                              '-p', f'max_knots:={MAX_KNOTS}'), log_path=log) as proc:
            teacher.proc = proc
            teacher.wait_for_node(proc, log)
            yield teacher
            assert proc.poll() is None, log.read_text()
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=10) == 0, log.read_text()
    finally:
        teacher.close()


@pytest.fixture(scope='module')
def learned(irl, task):
    """Learn on the node from one demonstration to the end; return (statuses, weights)."""
    irl.demo_pub.publish(demonstration(task, 'first'))
    irl.wait(lambda: irl.status and irl.status[-1].finished, 'MO-IRL to finish', proc=irl.proc,
             log=irl.log)
    irl.wait(lambda: irl.weights and irl.weights[-1].iteration == max(
        s.iteration for s in irl.status if s.step_accepted), 'the last accepted weights',
        timeout=DISCOVERY_TIMEOUT_S)
    return list(irl.status), list(irl.weights)


def test_demonstration_yields_weights_and_the_feature_distance_falls(irl, learned, task):
    status, weights = learned
    # IrlStatus every iteration, in order, finished only at the end.
    assert [s.iteration for s in status] == list(range(1, len(status) + 1))
    assert [s.finished for s in status] == [False] * (len(status) - 1) + [True]
    assert all(s.demonstrations == 1 for s in status)
    assert status[-1].message
    m2 = np.array([s.m2 for s in status])
    assert np.isfinite(m2).all()
    # The relative cost gap (the convergence test) is in each status, as the log says it.
    assert all(np.isfinite(s.cost_gap) for s in status)
    # The node publishes the status, then logs it: the line may come a moment later.
    wait_for(lambda: any(f'iteration {status[-1].iteration}: ' in line
                         and f'cost gap={status[-1].cost_gap:.3g}' in line
                         for line in log_lines(irl.log)),
             timeout=5.0, what="the last iteration's log line with its cost gap")
    # The log says which test stopped learning, and the latency of the first and last weights
    # from the demonstration's arrival (figures for the bench, never asserted).
    lines = log_lines(irl.log)
    assert any(re.search(r'demonstration .*\(problem \d+ ms, first solve \d+ ms, \d+ ms since '
                         r'it arrived\)', line) for line in lines)
    assert any(re.search(r'iteration 1: .*, first weights \d+ ms after the demonstration '
                         r'arrived\)', line) for line in lines)
    done = [line for line in lines if f'iteration {status[-1].iteration}: ' in line]
    assert re.search(r'last weights \d+ ms after the demonstration arrived\) - stopped by the '
                     r'(cost-gap test|stall test|step acceptance): ', done[-1]), done
    assert done[-1].endswith(status[-1].message)
    first, best, last = m2[0], m2.min(), m2[-1]
    print(f'{len(status)} iterations; m2 first {first:.4g}, best {best:.4g}, last {last:.4g}')
    assert best < first and last < first
    # CostWeights after every accepted step (a depth-1 latched topic: at least the last).
    accepted = [s.iteration for s in status if s.step_accepted]
    assert accepted and weights
    assert {w.iteration for w in weights} <= set(accepted)
    final = weights[-1]
    assert final.iteration == accepted[-1]
    assert final.source == CostWeights.SOURCE_IRL
    assert list(final.feature_names) == list(task.make_ocp().feature_names)
    values = np.array(final.values)
    assert np.isfinite(values).all() and (values >= 0).all()
    assert final.duration_s == pytest.approx(task.duration_s)
    # Each is a version, numbered 1, 2, ..., from the take whose arrival started learning.
    versions = [w.version for w in weights]
    assert versions == sorted(set(versions)) and final.version == len(accepted), versions
    assert all(w.demonstration_id == 'first' for w in weights)
    # ... and the same weights are in the state directory.
    saved = json.loads((irl.state / 'weights.json').read_text())
    assert saved['iteration'] == final.iteration and saved['version'] == final.version
    np.testing.assert_array_equal(saved['values'], values)
    assert [v['version'] for v in saved['versions']] == list(range(1, len(accepted) + 1))


def test_late_subscriber_receives_the_current_weights(irl, learned):
    """A late-starting MPC: transient_local delivers the latest weights on subscription."""
    _, weights = learned
    late: list[CostWeights] = []
    sub = irl.subscribe_weights(late)
    try:
        irl.wait(lambda: late, 'the late subscriber to get the weights',
                 timeout=DISCOVERY_TIMEOUT_S)
        assert len(late) == 1
        assert late[0].iteration == weights[-1].iteration
        assert list(late[0].values) == list(weights[-1].values)
    finally:
        irl.node.destroy_subscription(sub)


def test_bad_demonstrations_are_logged_and_nothing_accepted_is_lost(irl, learned, task):
    status, weights = learned
    traj = task.demonstration()
    short = demonstration(task, 'bad-short')
    short.trajectory.points = short.trajectory.points[:3]
    nan = demonstration(task, 'bad-nan')
    nan.trajectory.points[5].positions[2] = float('nan')
    six = [0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]  # joint 7 left out
    wrong = demonstration(task, 'bad-joints', Trajectory(xs=traj.xs[:, six], us=traj.us[:, :6],
                                                         dt=traj.dt),
                          joint_names=task.robot.joint_names[:6])
    # Joint order reversed and the data with it: consistent, but not the scene's order.
    order = list(range(6, -1, -1))
    reordered = demonstration(task, 'bad-order',
                              Trajectory(xs=traj.xs[:, order + [7 + i for i in order]],
                                         us=traj.us[:, order], dt=traj.dt),
                              joint_names=task.robot.joint_names[::-1])
    # Longer than max_knots: rejected before its problem is built.
    long = demonstration(task, 'bad-long', Trajectory(xs=np.vstack([traj.xs, traj.xs[1:]]),
                                                      us=np.vstack([traj.us, traj.us]),
                                                      dt=traj.dt))
    # An encoder glitch: joint 4 at 1e6 rad from knot 60 on.
    glitch_xs = np.array(traj.xs)
    glitch_xs[60:, 3] = 1e6
    glitch = demonstration(task, 'bad-limits', Trajectory(xs=glitch_xs, us=traj.us, dt=traj.dt))
    # No id: a replay of it could not be told from a new demonstration.
    no_id = demonstration(task, '')
    for msg in (short, long, nan, wrong, reordered, glitch, no_id):
        irl.demo_pub.publish(msg)
    # A valid demonstration afterwards (a shorter one: the first 0.6 s) is still learned, on
    # top of the first: iterations go on from the last one.
    n = 61
    part = Trajectory(xs=traj.xs[:n], us=traj.us[:n - 1], dt=traj.dt)
    irl.demo_pub.publish(demonstration(task, 'second', part))
    irl.wait(lambda: any(s.demonstrations == 2 for s in irl.status[len(status):]),
             'an iteration over both demonstrations', proc=irl.proc, log=irl.log)
    after = irl.status[len(status):]
    assert after[0].iteration == status[-1].iteration + 1 and after[0].demonstrations == 2
    assert irl.proc.poll() is None
    lines = log_lines(irl.log)
    errors = [line for line in lines if 'rejected' in line]
    assert any("demonstration 'bad-short' rejected: it has 3 knots; at least 10 are needed"
               in line for line in errors), errors
    assert any(f"demonstration 'bad-long' rejected: it has {2 * traj.horizon + 1} knots; at "
               f'most {MAX_KNOTS} are learned from (max_knots)' in line
               for line in errors), errors
    assert any("demonstration 'bad-nan' rejected" in line and 'knot 5 positions' in line
               and 'NaN' in line for line in errors), errors
    assert any("demonstration 'bad-joints' rejected" in line and 'has 6 joints' in line
               and "its scene 'kuka' has 7" in line for line in errors), errors
    assert any("demonstration 'bad-order' rejected" in line
               and "are not in the order of its scene 'kuka'" in line for line in errors), errors
    assert any("demonstration 'bad-limits' rejected: demonstration leaves the joint limits "
               'by more than 0.05 rad in 41 knots, first at knot 60' in line
               and 'iiwa_joint_4 1e+06 rad not in' in line for line in errors), errors
    assert any("demonstration '' rejected: it has no id; give each demonstration its own "
               "(demo_recorder's id_prefix)" in line for line in errors), errors
    assert len(errors) == 7, errors
    assert any("demonstration 'second': 61 knots, learning from 2 demonstration(s)" in line
               for line in lines), lines
    # Only the two accepted demonstrations are in the state directory.
    saved = sorted(p.name for p in (irl.state / 'demonstrations').glob('*.cdr'))
    assert saved == ['0000-first.cdr', '0001-second.cdr']


def test_reset_forgets_weights_and_demonstrations(irl, learned, task):
    response = irl.reset()
    assert response.success, response.message
    assert not (irl.state / 'weights.json').exists()
    assert list((irl.state / 'demonstrations').glob('*.cdr')) == []
    assert any('learner reset: weights and demonstrations forgotten' in line
               for line in log_lines(irl.log))
    # The forgotten weights and curve are not handed to a late joiner either.
    late_weights, late_status = [], []
    subs = [irl.subscribe_weights(late_weights), irl.node.create_subscription(
        IrlStatus, '/moirl/irl_status', late_status.append, STATUS_QOS)]
    irl.wait(lambda: all(sub.get_publisher_count() for sub in subs),
             'the late subscribers to match the new publishers', timeout=DISCOVERY_TIMEOUT_S)
    deadline = time.monotonic() + 1.0  # latched samples arrive right after the match
    while time.monotonic() < deadline:
        irl.spin()
    assert late_weights == [] and late_status == []
    for sub in subs:
        irl.node.destroy_subscription(sub)
    # The same demonstration again is new to the node: learning starts over from iteration 1
    # with one demonstration, from the initial weights.
    before = len(irl.status)
    irl.demo_pub.publish(demonstration(task, 'first'))
    irl.wait(lambda: len(irl.status) > before, 'the first iteration after ~/reset',
             proc=irl.proc, log=irl.log)
    again = irl.status[before]
    assert again.iteration == 1 and again.demonstrations == 1
    assert again.m2 == pytest.approx(learned[0][0].m2, rel=1e-9)  # same start, same step
