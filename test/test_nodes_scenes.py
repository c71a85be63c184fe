"""Weights that transfer between scenes, with real nodes over real DDS.

irl_node learns from takes in two scenes with other boxes (kuka, kuka_changed) into one
weight vector; mpc_node plans a new Scene with the weights it has, scene after scene; weights
learned in one scene drive the simulated arm round the boxes of the other. All hold by
default (per-link obstacle features, the same names in every scene).
"""

from __future__ import annotations

import os
import sys

from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus, Scene
from moirl_ros import api
from moirl_ros import conversions
from moirl_ros.core.demo import Trajectory
from moirl_ros.core.tasks import get_task
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import DISCOVERY_TIMEOUT_S, process, wait_for
from sensor_msgs.msg import JointState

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


def test_weights_learned_in_one_scene_drive_the_arm_round_the_boxes_of_another(side, tmp_path):
    """Weights learned in 'kuka', as CostWeights, to an mpc_node in 'kuka_changed'."""
    report = api.learn('kuka', n_rollouts=0)
    changed_file = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'config', 'kuka_changed.yaml')
    target = get_task('kuka_changed', scene=changed_file)
    assert report.task.feature_names == target.feature_names
    states: list[JointState] = []
    side.node.create_subscription(JointState, '/joint_states', states.append, 100)
    sim_log, mpc_log = tmp_path / 'sim_node.log', tmp_path / 'mpc_node.log'
    with process([os.path.join(BIN, 'sim_node'), '--ros-args', '-p',
                  f'scene_file:={changed_file}'], log_path=sim_log) as sim, \
            process([MPC_NODE], log_path=mpc_log) as mpc:
        def logs():
            return (f'--- sim_node:\n{sim_log.read_text(errors="replace")}\n--- mpc_node:\n'
                    f'{mpc_log.read_text(errors="replace")}')

        def alive():
            assert sim.poll() is None and mpc.poll() is None, logs()
            return True
        wait_for(lambda: alive() and len(states) > 0
                 and side.scene_pub.get_subscription_count() > 0,
                 timeout=DISCOVERY_TIMEOUT_S + 15, what='sim_node and mpc_node',
                 spin=side.spin)
        pub = side.node.create_publisher(CostWeights, '/moirl/weights', LATCHED)
        wait_for(lambda: alive() and pub.get_subscription_count() > 0,
                 timeout=DISCOVERY_TIMEOUT_S + 15, what='mpc_node to hear weights',
                 spin=side.spin)
        start = len(states)
        pub.publish(conversions.weights_to_msg(
            report.result.feature_names, report.result.weights, iteration=1,
            source=CostWeights.SOURCE_IRL, duration_s=report.task.duration_s))
        names = list(states[-1].name)

        def goal_distance() -> float:
            q = np.array(states[-1].position)
            traj = Trajectory(xs=np.hstack([q, np.zeros_like(q)])[None],
                              us=np.zeros((0, len(q))), dt=0.01)
            return target.goal_distance(traj)
        try:
            wait_for(lambda: alive() and goal_distance() < target.goal_tolerance,
                     timeout=60, what='the end effector at the goal of kuka_changed',
                     spin=side.spin)
        except TimeoutError as exc:
            raise AssertionError(f'{exc}: {goal_distance():.3f} m\n{logs()}') from None
        assert names == list(target.robot.joint_names)
        qs = np.array([s.position for s in states[start:]])
        motion = Trajectory(xs=np.hstack([qs, np.zeros_like(qs)]),
                            us=np.zeros((len(qs) - 1, qs.shape[1])), dt=1.0 / 250)
        clearance = target.clearance(motion)
        print(f'{len(qs)} joint states, smallest clearance {clearance.min() * 1e3:.1f} mm')
        assert target.collisions(motion) == 0, f'penetration {-clearance.min() * 1e3:.1f} mm'
        assert 'penetrates' not in sim_log.read_text(errors='replace'), logs()
        assert 'weights from irl iteration 1 applied' in mpc_log.read_text(errors='replace')
