"""Real-time factor of the simulator: MujocoSim alone, and sim_node with a 100 Hz commander.

Prints min / median over repeated runs (or 1 s windows):
  * MujocoSim alone: 1 s of 1 kHz physics stepped in 4-step batches (what sim_node does at
    250 Hz), in torque mode and in the gravity-compensated hold; RTF = 1 s / wall time;
  * sim_node (a real process) with a 100 Hz effort publisher in another process: the achieved
    RTF (simulated time of the JointState stamps per wall second, 1 s windows) at
    real_time_factor 1 and 20 (20 shows the headroom a loaded machine leaves), and the node's
    CPU use (fraction of one core).

Usage: python bench/bench_sim.py [--seconds S]   (run by ``make bench``)
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)


def bench_alone(repeats: int = 10) -> None:
    import numpy as np

    from sim_bridge.mujoco_sim import MujocoSim

    sim = MujocoSim('iiwa14')
    for mode in ('torque', 'hold'):
        rtfs = []
        for _ in range(repeats):
            sim.reset(sim.robot.q_home)
            if mode == 'torque':
                sim.apply(np.asarray(sim.data.qfrc_bias))
            t0 = time.perf_counter()
            for _ in range(250):
                sim.step(4)
            rtfs.append(1.0 / (time.perf_counter() - t0))
        print(f'MujocoSim alone, {mode:6s}: real-time factor min {min(rtfs):7.1f}  '
              f'median {statistics.median(rtfs):7.1f}  (1 s at 1 kHz, {repeats} runs)')


def commander() -> None:
    """Another process: publish the latest measured effort at 100 Hz (the arm stays put)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node('bench_commander')
    qos = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64MultiArray, '/effort_controller/commands', qos)
    latest = {}
    node.create_subscription(JointState, '/joint_states',
                             lambda m: latest.__setitem__('effort', list(m.effort)), qos)
    node.create_timer(0.01, lambda: 'effort' in latest and pub.publish(
        Float64MultiArray(data=latest['effort'])))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def bench_node(rtf: float, seconds: float) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState

    sim_node = os.path.join(os.path.dirname(sys.executable), 'sim_node')
    with tempfile.TemporaryDirectory() as tmp:
        params = os.path.join(tmp, 'params.yaml')
        with open(params, 'w') as fh:
            fh.write(f'sim_node:\n  ros__parameters:\n    real_time_factor: {rtf}\n')
        sim_log = open(os.path.join(tmp, 'sim.log'), 'w+')
        sim = subprocess.Popen([sim_node, '--ros-args', '--params-file', params],
                               stdout=sim_log, stderr=subprocess.STDOUT)
        cmd = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--commander'],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        context = rclpy.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('bench_sim_probe', context=context)
        samples: list[tuple[float, float]] = []  # (wall s, stamp s)
        node.create_subscription(
            JointState, '/joint_states',
            lambda m: samples.append((time.monotonic(),
                                      m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)),
            QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            deadline = time.monotonic() + 20.0
            # Measure once the commander is in the loop (it subscribes joint states too).
            while time.monotonic() < deadline and (
                    node.count_subscribers('/joint_states') < 2 or len(samples) < 10
                    or node.count_publishers('/effort_controller/commands') < 1):
                executor.spin_once(timeout_sec=0.05)
            samples.clear()
            cpu0, wall0 = _cpu_seconds(sim.pid), time.monotonic()
            while time.monotonic() < wall0 + seconds:
                executor.spin_once(timeout_sec=0.05)
            cpu = (_cpu_seconds(sim.pid) - cpu0) / (time.monotonic() - wall0)
        finally:
            for proc in (cmd, sim):
                proc.send_signal(2)
            for proc in (cmd, sim):
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            sim_log.seek(0)
            summary = [line.strip() for line in sim_log if 'stopping after' in line]
            sim_log.close()
    windows = []
    start = 0
    for i, (wall, _) in enumerate(samples):
        if wall - samples[start][0] >= 1.0:
            windows.append((samples[i][1] - samples[start][1]) / (wall - samples[start][0]))
            start = i
    if not windows:
        print(f'sim_node at real_time_factor {rtf:g}: no joint states received')
        return
    print(f'sim_node + 100 Hz commander, real_time_factor {rtf:4g}: achieved min '
          f'{min(windows):6.2f}  median {statistics.median(windows):6.2f}  '
          f'({len(windows)} x 1 s windows; node CPU {100 * cpu:.0f} % of a core)')
    if summary:
        print(f'    sim_node: {summary[-1].split("]", 1)[-1].strip()}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0,
                        help='measuring time per sim_node run (s)')
    parser.add_argument('--commander', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.commander:
        commander()
        return 0
    from moirl_ros.ros_domain import use_local_domain
    use_local_domain()
    bench_alone()
    for rtf in (1.0, 20.0):
        bench_node(rtf, args.seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
