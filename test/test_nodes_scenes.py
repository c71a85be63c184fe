"""Weights that transfer between scenes, with real nodes over real DDS.

irl_node learns from takes in two scenes with other boxes (kuka, kuka_changed) into one
weight vector; mpc_node plans a new Scene with the weights it has, scene after scene. Both
hold by default (per-link obstacle features, the same names in every scene).
"""

from __future__ import annotations

import os
import sys

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus, Scene
from moirl_ros import conversions
from moirl_ros.core.tasks import get_task
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for

BIN = os.path.dirname(sys.executable)
IRL_NODE = os.path.join(BIN, 'irl_node')
MPC_NODE = os.path.join(BIN, 'mpc_node')
#: Two MO-IRL runs on the Kuka under load.
LEARN_TIMEOUT_S = 180.0


class Side:
    """The test's node: demonstrations, scenes and weights out; weights and status in."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('scenes_test', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.demo_pub = self.node.create_publisher(Demonstration, '/moirl/demonstration',
                                                   DEMONSTRATION_QOS)
        self.scene_pub = self.node.create_publisher(Scene, '/moirl/scene', LATCHED)
        self.weights: list[CostWeights] = []
        self.status: list[IrlStatus] = []
        self.weights_sub = self.node.create_subscription(
            CostWeights, '/moirl/weights', self.weights.append, LATCHED)
        self.status_sub = self.node.create_subscription(
            IrlStatus, '/moirl/irl_status', self.status.append, STATUS_QOS)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture()
def side():
    s = Side()
    yield s
    s.close()


def _take(task, demo_id):
    return conversions.demonstration_to_msg(
        task.demonstration(), scene_msg=conversions.scene_to_msg(task.scene),
        joint_names=task.robot.joint_names, demo_id=demo_id)


def test_irl_node_learns_one_weight_vector_from_takes_in_two_scenes_and_mpc_node_plans_both(
        side, tmp_path):
    kuka, changed = get_task('kuka'), get_task('kuka_changed')
    assert kuka.feature_names == changed.feature_names
    irl_log, mpc_log = tmp_path / 'irl_node.log', tmp_path / 'mpc_node.log'

    def text(log):
        return log.read_text(errors='replace')
    with process([IRL_NODE, '--ros-args', '-p', 'seed:=0'], log_path=irl_log) as irl, \
            process([MPC_NODE], log_path=mpc_log) as mpc:
        def alive():
            for name, proc, log in (('irl_node', irl, irl_log), ('mpc_node', mpc, mpc_log)):
                assert proc.poll() is None, f'{name} exited:\n{text(log)}'
            return True
        wait_for(lambda: alive() and side.demo_pub.get_subscription_count() > 0
                 and side.status_sub.get_publisher_count() > 0
                 and side.scene_pub.get_subscription_count() > 0
                 and side.weights_sub.get_publisher_count() >= 1,
                 timeout=DISCOVERY_TIMEOUT_S + 15, what='the nodes to match', spin=side.spin)
        side.demo_pub.publish(_take(kuka, 'kuka_0'))
        side.demo_pub.publish(_take(changed, 'changed_0'))
        wait_for(lambda: alive() and any(s.demonstrations == 2 and s.finished
                                         for s in side.status),
                 timeout=LEARN_TIMEOUT_S, what='learning over both takes to finish',
                 spin=side.spin)
        assert 'rejected' not in text(irl_log), text(irl_log)
        wait_for(lambda: side.weights and side.weights[-1].iteration == max(
            s.iteration for s in side.status if s.step_accepted),
            timeout=DISCOVERY_TIMEOUT_S, what='the last weights', spin=side.spin)
        final = side.weights[-1]
        assert list(final.feature_names) == list(kuka.feature_names)
        # mpc_node has the weights (on /moirl/weights); each new scene is planned with them.
        for n, task in enumerate((kuka, changed), start=1):
            side.scene_pub.publish(conversions.scene_to_msg(task.scene))
            wait_for(lambda: alive() and text(mpc_log).count('applied') >= n,
                     timeout=60, what=f'mpc_node to apply the weights in scene {task.name}',
                     spin=side.spin)
            assert f"scene '{task.name}'" in text(mpc_log)
        assert 'rejected' not in text(mpc_log), text(mpc_log)
