"""irl_node's learning on demand (auto_learn false, ~/learn), weight versions and ~/undo.

Real irl_node processes over real DDS; one node with a state directory, restarted once.
"""

from __future__ import annotations

import json
import subprocess
import time

from moirl_msgs.msg import CostWeights
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
from moirl_ros.learning_state import LearningState, StateError
from moirl_ros.nodes.irl_node import versions_qos
from moirl_ros.nodes.qos import LATCHED
import pytest
from ros_helpers import DISCOVERY_TIMEOUT_S, process
from std_srvs.srv import Trigger
from test_nodes_irl import demonstration, irl_argv, LEARN_TIMEOUT_S, log_lines, Teacher

#: Iteration cap of each learning run: short runs, several versions each.
MAX_ITER = 6


class Client(Teacher):
    """The Teacher, with ~/learn, ~/undo and the version history."""

    def __init__(self, name: str) -> None:
        super().__init__(name, node_name='irl_versions')
        self.learn_client = self.node.create_client(Trigger, '/irl_versions/learn')
        self.undo_client = self.node.create_client(Trigger, '/irl_versions/undo')

    def call(self, client, what: str) -> Trigger.Response:
        self.wait(client.service_is_ready, f'the {what} service', timeout=DISCOVERY_TIMEOUT_S)
        future = client.call_async(Trigger.Request())
        self.wait(future.done, f'{what} to answer', timeout=40)
        return future.result()

    def learn(self) -> Trigger.Response:
        return self.call(self.learn_client, '~/learn')

    def undo(self) -> Trigger.Response:
        return self.call(self.undo_client, '~/undo')

    def late_weights(self, topic: str = '/moirl/weights', qos=LATCHED, count: int = 1,
                     ) -> list[CostWeights]:
        """Return what a subscriber joining now gets on ``topic`` (``count`` samples or more)."""
        got: list[CostWeights] = []
        sub = self.node.create_subscription(CostWeights, topic, got.append, qos)
        try:
            self.wait(lambda: len(got) >= count, f'a late subscriber to get {count} on {topic}',
                      timeout=DISCOVERY_TIMEOUT_S)
            return list(got)
        finally:
            self.node.destroy_subscription(sub)


@pytest.fixture(scope='module')
def task():
    return get_task('kuka')


def node_argv(state) -> list[str]:
    return irl_argv('-r', '__node:=irl_versions', '-p', f'state_dir:={state}',
                    '-p', 'auto_learn:=false', '-p', f'moirl.max_iter:={MAX_ITER}')


def test_max_versions_below_2_exits_2_naming_it():
    done = subprocess.run(irl_argv('-p', 'max_versions:=1'), capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert 'parameter max_versions must be >= 2, got 1' in done.stderr, done.stderr


def test_a_weights_file_of_before_versions_reads_as_version_1(tmp_path):
    state = LearningState(tmp_path)
    old = {'iteration': 4, 'feature_names': ['running/goal', 'terminal/goal'],
           'values': [0.5, 2.0], 'last_iteration': 5, 'duration_s': 1.0, 'demonstrations': 1,
           'finished': 'converged'}
    state.weights_path.write_text(json.dumps(old))
    record = state.load_weights()
    assert record['version'] == 1 and record['demonstration_id'] == ''
    assert record['versions'] == [{'version': 1, 'parent': 0, 'iteration': 4,
                                   'values': [0.5, 2.0], 'duration_s': 1.0,
                                   'demonstrations': 1, 'demonstration_id': '',
                                   'stamp_ns': 0}]
    # A current version that is not kept is no valid record.
    state.weights_path.write_text(json.dumps({**old, 'version': 3, 'versions': record[
        'versions']}))
    with pytest.raises(StateError, match='current version 3 is not among the kept'):
        state.load_weights()


def test_learn_on_demand_versions_undo_and_restart(tmp_path, task):
    state = tmp_path / 'state'
    client = Client('irl_versions_client')
    try:
        log1 = tmp_path / 'irl_first.log'
        with process(node_argv(state), log_path=log1) as proc:
            def wait(predicate, what, timeout=LEARN_TIMEOUT_S):
                client.wait(predicate, what, timeout=timeout, proc=proc, log=log1)

            client.wait_for_node(proc, log1)
            # Nothing to learn from, nothing to undo.
            refused = client.learn()
            assert not refused.success and refused.message == \
                'no demonstration to learn from yet', refused
            refused = client.undo()
            assert not refused.success and refused.message == 'no weights yet: nothing to undo'

            # A demonstration is checked and kept, and learning waits.
            client.demo_pub.publish(demonstration(task, 'take-1'))
            wait(lambda: any("demonstration 'take-1': 101 knots, kept: learning waits for "
                             '~/learn (1 demonstration(s) waiting, 0 learned from)' in line
                             for line in log_lines(log1)), 'the demonstration to be kept')
            assert (state / 'demonstrations' / '0000-take-1.cdr').exists()
            deadline = time.monotonic() + 1.0  # an iteration takes ~0.2 s: it would show
            while time.monotonic() < deadline:
                client.spin()
            assert client.status == [] and client.weights == []

            started = client.learn()
            assert started.success, started.message
            assert started.message == ('learning over 1 demonstration(s) (1 new) from the '
                                       'initial weights')
            # Learning runs now (its first iteration has not ended before this call).
            busy = client.learn()
            assert not busy.success and busy.message.startswith(
                'learning is already running'), busy.message
            wait(lambda: client.status and client.status[-1].finished, 'learning to finish')
            accepted = [s.iteration for s in client.status if s.step_accepted]
            wait(lambda: client.weights and client.weights[-1].iteration == accepted[-1],
                 'the last weights')
            # Each accepted step is a version: 1, 2, ... (a depth-1 latched topic: the
            # subscriber may miss some, never the order), from take-1.
            versions = [w.version for w in client.weights]
            assert versions == sorted(set(versions)) and versions[-1] == len(accepted), versions
            assert all(w.demonstration_id == 'take-1' for w in client.weights)
            # Every version is kept on /moirl/weight_versions, for a late joiner.
            history = client.late_weights('/moirl/weight_versions',
                                          versions_qos(200), count=len(accepted))
            assert [h.version for h in history] == list(range(1, len(accepted) + 1))
            assert [h.iteration for h in history] == accepted
            assert history[-1].values == client.weights[-1].values
            n = len(accepted)
            assert n >= 2, 'this test needs two versions to undo one'

            # Undo: the version before comes back, to a late subscriber too, and learning is
            # said to have stopped.
            n_status = len(client.status)
            back = client.undo()
            assert back.success, back.message
            assert back.message.startswith(f'undo: version {n - 1} restored (weights of '
                                           f'iteration {accepted[-2]}) instead of version {n}')
            wait(lambda: client.weights[-1].version == n - 1, 'the undone weights')
            late = client.late_weights()
            assert len(late) == 1 and late[0].version == n - 1
            assert late[0].iteration == accepted[-2]
            assert late[0].values == history[-2].values
            wait(lambda: len(client.status) > n_status, 'the status of the undo')
            said = client.status[-1]
            assert said.finished and not said.step_accepted and said.message == back.message
            saved = json.loads((state / 'weights.json').read_text())
            assert saved['version'] == n - 1 and saved['iteration'] == accepted[-2]
            assert saved['values'] == list(history[-2].values)
            # ... back to version 1, and no further.
            for k in range(n - 2, 0, -1):
                assert client.undo().success
                wait(lambda k=k: client.weights[-1].version == k, f'version {k} back')
            refused = client.undo()
            assert not refused.success
            assert refused.message == ('version 1 is the first: there is no earlier version '
                                       'to go back to'), refused.message

            # A second take, then ~/learn: learning on from version 1 over both; the new
            # versions are numbered on, and one undo goes back along the way they came.
            traj = task.demonstration()
            client.demo_pub.publish(demonstration(
                task, 'take-2', Trajectory(xs=traj.xs[:61], us=traj.us[:60], dt=traj.dt)))
            wait(lambda: any("demonstration 'take-2': 61 knots, kept" in line
                             for line in log_lines(log1)), 'the second take to be kept')
            n_status = len(client.status)
            started = client.learn()
            assert started.message == ('learning over 2 demonstration(s) (1 new) from '
                                       'version 1'), started.message
            wait(lambda: any(s.finished for s in client.status[n_status:]),
                 'the second learning to finish')
            second = [s for s in client.status[n_status:] if s.step_accepted]
            assert second, 'no step accepted from version 1 over both takes'
            assert second[0].iteration == client.status[n_status - 1].iteration + 1
            wait(lambda: client.weights[-1].version == n + len(second), 'the last new version')
            assert client.weights[-1].demonstration_id == 'take-2'
            assert all(s.demonstrations == 2 for s in client.status[n_status:])
            back = client.undo()
            expected = n + len(second) - 1 if len(second) > 1 else 1
            assert back.message.startswith(f'undo: version {expected} restored'), back.message
            wait(lambda: client.weights[-1].version == expected, 'the undone version')
            current = client.weights[-1]
            m = n + len(second)

        # Restarted on the same state_dir: the current version and the history are kept.
        client.subscribe()
        client.node.destroy_publisher(client.demo_pub)
        log2 = tmp_path / 'irl_second.log'
        with process(node_argv(state), log_path=log2) as proc:
            client.wait(lambda: client.weights, 'the current weights after the restart',
                        proc=proc, log=log2)
            assert client.weights[0].version == current.version
            assert client.weights[0].values == current.values
            history = client.late_weights('/moirl/weight_versions', versions_qos(200),
                                          count=m)
            assert [h.version for h in history] == list(range(1, m + 1))
            assert [h.demonstration_id for h in history] == ['take-1'] * n + ['take-2'] * (m - n)
            # Learning had stopped (the undo): it stays so; the status says so.
            client.wait(lambda: client.status, 'the status after the restart', proc=proc,
                        log=log2)
            assert client.status[0].finished
            assert client.status[0].message.startswith(f'undo: version {current.version}')
            # The undo chain goes on where it was.
            back = client.undo()
            assert back.success, back.message
            client.wait(lambda: client.weights[-1].version < current.version,
                        'an undo after the restart', proc=proc, log=log2)
            text = log2.read_text()
            assert f'current version {current.version}, {m} version(s) kept' in text, text
            assert "restored demonstration 'take-1': 101 knots, learning from 1" in text, text
            assert "restored demonstration 'take-2': 61 knots, learning from 2" in text, text
            assert not any(f'iteration {client.status[-1].iteration + 1}: ' in line
                           for line in log_lines(log2))
    finally:
        client.close()


def test_undo_while_learning_runs_stops_it_and_a_new_demonstration_learns_on(tmp_path, task):
    """auto_learn (the default): an undo between two iterations stops the learning.

    Then a new take learns on from the restored version, over both takes.
    """
    client = Client('irl_undo_client')
    log = tmp_path / 'irl.log'
    argv = irl_argv('-r', '__node:=irl_versions', '-p', f'state_dir:={tmp_path / "state"}')
    try:
        with process(argv, log_path=log) as proc:
            def wait(predicate, what, timeout=LEARN_TIMEOUT_S):
                client.wait(predicate, what, timeout=timeout, proc=proc, log=log)

            client.wait_for_node(proc, log)
            client.demo_pub.publish(demonstration(task, 'take-a'))
            # Version 2 comes ~0.5 s into a run of ~15 iterations (~3 s).
            wait(lambda: client.weights and client.weights[-1].version >= 2, 'version 2')
            assert not any(s.finished for s in client.status), 'learning ended too soon'
            back = client.undo()
            assert back.success, back.message
            undone = max(w.version for w in client.weights)
            restored = int(back.message.split()[2])
            assert restored < undone and '; the learning that ran stopped' in back.message, \
                back.message
            wait(lambda: client.status and client.status[-1].message == back.message,
                 'the status of the undo')
            n_status = len(client.status)
            deadline = time.monotonic() + 1.0  # an iteration takes ~0.2 s: it would show
            while time.monotonic() < deadline:
                client.spin()
            assert len(client.status) == n_status, [s.message for s in client.status]
            assert client.weights[-1].version == restored
            # A new take learns on from the restored version over both, numbered on.
            traj = task.demonstration()
            client.demo_pub.publish(demonstration(
                task, 'take-b', Trajectory(xs=traj.xs[:61], us=traj.us[:60], dt=traj.dt)))
            wait(lambda: len(client.status) > n_status, 'an iteration over both takes')
            assert client.status[n_status].demonstrations == 2
            assert client.status[n_status].iteration == client.status[n_status - 1].iteration + 1
            wait(lambda: client.status[-1].finished, 'learning over both takes to finish')
            history = client.late_weights('/moirl/weight_versions', versions_qos(200),
                                          count=max(w.version for w in client.weights))
            new = [h for h in history if h.version > undone]
            # Numbered on after the undone ones, from take-b.
            assert [h.version for h in new] == list(range(undone + 1, undone + 1 + len(new)))
            assert all(h.demonstration_id == 'take-b' for h in new)
            print(f'undo during learning: version {undone} -> {restored}; then '
                  f'{len(new)} version(s) from take-b')
    finally:
        client.close()


def test_a_kept_demonstration_is_checked_as_a_learned_one(task):
    """add(learn=False) keeps what the learner would learn from: a take in another scene too.

    The obstacle features are per link, summed over the boxes: the same names in every scene.
    ~/learn then learns from the kept ones with no surprise.
    """
    from moirl_ros import conversions
    from moirl_ros.learning import DemonstrationLearner

    learning = DemonstrationLearner(task='kuka', oc_max_iter=3)
    assert learning.add(demonstration(task, 'kept'), learn=False) is not None
    assert learning.pending_ids == ['kept'] and learning.learner is None
    assert not learning.busy
    changed = get_task('kuka_changed')
    other = conversions.demonstration_to_msg(
        changed.demonstration(), scene_msg=conversions.scene_to_msg(changed.scene),
        joint_names=changed.robot.joint_names, demo_id='elsewhere')
    assert learning.add(other, learn=False) is not None
    assert learning.pending_ids == ['kept', 'elsewhere']
    assert learning.seen_ids == {'kept', 'elsewhere'}
    assert learning.learn_pending() == []
    assert learning.n_learned == 2 and learning.busy and learning.pending_ids == []
