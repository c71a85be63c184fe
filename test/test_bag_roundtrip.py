"""Issue 6 round trip: record, replay into a real irl_node, learn offline from the same bag.

A recorded demonstration, replayed with `moirl replay` into a real irl_node, arrives field for
field (floats exact), and `moirl learn --bag` offline learns the same weights as irl_node
online from it, with the same seed.
"""

from __future__ import annotations

import json
import os
import sys

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus
from moirl_ros import bags, conversions
from moirl_ros.core.tasks import get_task
from moirl_ros.msg_utils import message_to_dict
from moirl_ros.nodes.qos import LATCHED as WEIGHTS_QOS
from moirl_ros.nodes.qos import STATUS_QOS
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import DISCOVERY_TIMEOUT_S, process, python_module, resume_replay, wait_for
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

BIN = os.path.dirname(sys.executable)
IRL_NODE = os.path.join(BIN, 'irl_node')
MOIRL = os.path.join(BIN, 'moirl')
DEMO_ID = 'roundtrip-0001'
LEARN_TIMEOUT_S = 60.0
LATCHED = QoSProfile(depth=100, history=QoSHistoryPolicy.KEEP_LAST,
                     reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
T0_NS = 1_700_000_000_123_456_789


def record(path, task) -> Demonstration:
    """Write a demonstration bag as the demo recorder writes it.

    The JointState stream, the Scene and the Demonstration (the Kuka expert's, full-precision
    floats).
    """
    traj = task.demonstration()
    names = list(task.robot.joint_names)
    scene = conversions.scene_to_msg(task.scene)
    demo = conversions.demonstration_to_msg(traj, scene_msg=scene, joint_names=names,
                                            demo_id=DEMO_ID)
    demo.header.stamp.sec, demo.header.stamp.nanosec = 1_700_000_000, 987_654_321
    n = len(names)
    stream = []
    for k, x in enumerate(traj.xs):
        stamp = T0_NS + k * 10_000_000
        js = JointState(name=names, position=x[:n].tolist(), velocity=x[n:].tolist(),
                        effort=traj.us[min(k, traj.horizon - 1)].tolist())
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        stream.append((stamp, serialize_message(js)))
    with bags.DemonstrationBag(path) as bag:
        bag.append(stream, serialize_message(demo), serialize_message(scene),
                   timestamp_ns=stream[-1][0] + 1)
    return demo


class Probe:

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('roundtrip_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.demos: list[Demonstration] = []
        self.weights: list[CostWeights] = []
        self.status: list[IrlStatus] = []
        self.demo_sub = self.node.create_subscription(
            Demonstration, bags.DEMONSTRATION_TOPIC, self.demos.append, LATCHED)
        self.weights_sub = self.node.create_subscription(
            CostWeights, '/moirl/weights', self.weights.append, WEIGHTS_QOS)
        self.status_sub = self.node.create_subscription(
            IrlStatus, '/moirl/irl_status', self.status.append, STATUS_QOS)
        self.resume = self.node.create_client(Trigger, '/moirl_replay/resume')

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe():
    p = Probe()
    yield p
    p.close()


def test_replayed_demonstration_arrives_exactly_and_online_learning_matches_offline(
        tmp_path, probe):
    task = get_task('kuka')
    bag = tmp_path / 'demo_bag'
    recorded = record(bag, task)
    # Messages compare decoded, field for field (floats with ==): their CDR bytes do not,
    # rclpy's serialize_message leaves alignment padding uninitialised.
    (stored,) = bags.read_demonstrations(bag)
    assert bags.message_to_dict(stored) == message_to_dict(recorded)

    state = tmp_path / 'irl_state'
    logs = {name: tmp_path / f'{name}.log' for name in ('irl', 'replay', 'learn')}
    offline_json = tmp_path / 'offline.json'

    def alive(*procs):
        for name, proc in procs:
            if proc.poll() not in (None, 0) or (name == 'irl' and proc.poll() is not None):
                raise AssertionError(f'{name} exited with {proc.returncode}:\n'
                                     + logs[name].read_text(errors='replace'))

    with process([IRL_NODE, '--ros-args', '-p', f'state_dir:={state}', '-p', 'seed:=0'],
                 log_path=logs['irl']) as irl, \
            process(python_module('moirl_ros.cli', 'replay', str(bag), '--topics',
                                  bags.DEMONSTRATION_TOPIC, '--start-paused',
                                  # irl_node and this probe, as the replay itself sees them:
                                  # the probe's view of the graph can be ahead of the replay's.
                                  '--wait-for-subscribers', '30', '--subscribers', '2',
                                  '--progress', '0'), log_path=logs['replay']) as replay, \
            process([MOIRL, 'learn', '--bag', str(bag), '--json', str(offline_json), '--seed',
                     '0', '--rollouts', '0'], log_path=logs['learn']) as learn:
        procs = (('irl', irl), ('replay', replay), ('learn', learn))
        # Start the replay once irl_node and this probe both subscribe to its topic and the
        # probe sees the irl_node's outputs.
        wait_for(lambda: (alive(*procs) is None
                          and probe.node.count_subscribers(bags.DEMONSTRATION_TOPIC) >= 2
                          and probe.demo_sub.get_publisher_count() > 0
                          and probe.weights_sub.get_publisher_count() > 0
                          and probe.status_sub.get_publisher_count() > 0
                          and probe.resume.service_is_ready()),
                 timeout=DISCOVERY_TIMEOUT_S + 15, what='irl_node and the replay to match',
                 spin=probe.spin)
        resume_replay(probe.resume, logs['replay'], spin=probe.spin)
        wait_for(lambda: alive(*procs) is None and probe.status and probe.status[-1].finished,
                 timeout=LEARN_TIMEOUT_S, what='irl_node to finish learning', spin=probe.spin)
        wait_for(lambda: alive(*procs) is None and learn.poll() == 0,
                 timeout=LEARN_TIMEOUT_S, what='moirl learn --bag to finish', spin=probe.spin)
        wait_for(lambda: replay.poll() is not None, timeout=15, what='the replay to end',
                 spin=probe.spin)
    assert replay.returncode == 0, logs['replay'].read_text()
    assert 'sent 1/1 messages' in logs['replay'].read_text()

    # Field for field, floats exact: what this probe received, and what irl_node received
    # (it saves the message as received, serialised, in its state directory).
    assert len(probe.demos) == 1
    assert message_to_dict(probe.demos[0]) == message_to_dict(recorded)
    saved = sorted((state / 'demonstrations').glob('*.cdr'))
    assert [p.name for p in saved] == [f'0000-{DEMO_ID}.cdr']
    received = deserialize_message(saved[0].read_bytes(), Demonstration)
    assert message_to_dict(received) == message_to_dict(recorded)
    text = logs['irl'].read_text()
    assert f"demonstration '{DEMO_ID}': {len(recorded.trajectory.points)} knots" in text

    # Online (irl_node, seed 0) and offline (moirl learn --bag, seed 0): the same weights.
    online = json.loads((state / 'weights.json').read_text())
    offline = json.loads(offline_json.read_text())
    names = list(task.make_ocp().feature_names)
    assert online['feature_names'] == names and list(offline['weights']) == names
    final = probe.weights[-1]
    assert final.iteration == online['iteration']
    np.testing.assert_array_equal(final.values, online['values'])
    offline_w = np.array([offline['weights'][n] for n in names])
    online_w = np.array(online['values'])
    print(f'online: {probe.status[-1].iteration} iterations ({probe.status[-1].message}); '
          f"offline: {offline['iterations']} iterations ({offline['message']}); "
          f'largest relative difference '
          f'{np.max(np.abs(online_w - offline_w) / np.maximum(np.abs(offline_w), 1e-300)):.2g}')
    assert offline['iterations'] == probe.status[-1].iteration
    np.testing.assert_allclose(online_w, offline_w, rtol=1e-9, atol=0)
