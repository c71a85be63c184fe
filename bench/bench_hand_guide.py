"""Speed of the hand-guiding controller: compute time per call, and the node's command rate.

Prints two tables (no assertion):
  * ImpedanceController.torque alone: median and p99 time per call (us), without boxes and
    with the Kuka task's four boxes, at states along a drag of the arm;
  * hand_guide against a running sim_node (both real processes, 250 Hz joint states), enabled,
    while this process drags the handle round a 10 cm circle at 0.3 m/s: joint states and
    commands per second (1 s windows, median and min), commands per joint state, the end
    effector's distance to the handle, and each node's CPU use.

Usage: python bench/bench_hand_guide.py [--seconds S] [--calls N]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

SPEED = 0.3      # m/s, the handle's speed round the circle
RADIUS = 0.1     # m


def _percentile(values, p: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(math.ceil(p / 100.0 * len(values))) - 1)]


def bench_compute(calls: int) -> None:
    import numpy as np

    from moirl_ros.core.impedance import ImpedanceController
    from moirl_ros.core.residuals import native_available
    from moirl_ros.robots import load_robot, Scene
    from sim_bridge.mujoco_sim import MujocoSim
    from sim_bridge.scene import load_scene

    scene, _ = load_scene(os.path.join(REPO, 'config', 'kuka.yaml'))
    robot = load_robot('iiwa14')
    # States along a drag: the controller's own closed loop in MuJoCo, recorded once.
    sim = MujocoSim(robot, Scene(), q0=scene.start)
    ctrl = ImpedanceController(robot, posture=scene.start)
    x0 = sim.state().ee_position
    states = []
    for k in range(calls):
        t = 0.004 * k
        angle = SPEED / RADIUS * t
        handle = x0 + RADIUS * np.array([math.cos(angle) - 1.0, math.sin(angle), 0.0])
        s = sim.state()
        states.append((s.q, s.v, handle))
        sim.apply(ctrl.torque(s.q, s.v, handle))
        sim.step(4)
    print(f'ImpedanceController.torque, {calls} calls along a drag (capsule-box distance: '
          f'{"compiled" if native_available() else "Python"})')
    print(f'  {"boxes":>5} | {"median us":>9} | {"p99 us":>8}')
    for boxes in ((), scene.boxes):
        ctrl = ImpedanceController(robot, boxes=boxes, posture=scene.start)
        times = []
        for q, v, h in states:
            t0 = time.perf_counter()
            ctrl.torque(q, v, h)
            times.append(time.perf_counter() - t0)
        print(f'  {len(boxes):5d} | {1e6 * statistics.median(times):9.0f} | '
              f'{1e6 * _percentile(times, 99):8.0f}')


def _cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as fh:
        fields = fh.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _windows(times: list[float], start: float, end: float) -> list[float]:
    """Return the counts per 1 s window between start and end."""
    n = int(end - start)
    counts = [0] * n
    for t in times:
        k = int(t - start)
        if 0 <= k < n:
            counts[k] += 1
    return [float(c) for c in counts]


def bench_node(seconds: float) -> None:
    import numpy as np
    import pinocchio as pin
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import SetBool

    from moirl_ros.robots import load_robot

    sim_node = os.path.join(os.path.dirname(sys.executable), 'sim_node')
    qos = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
    robot = load_robot('iiwa14')
    data = robot.model.createData()
    with tempfile.TemporaryDirectory() as tmp:
        logs = {name: open(os.path.join(tmp, f'{name}.log'), 'w+')
                for name in ('sim_node', 'hand_guide')}
        procs = {
            'sim_node': subprocess.Popen(
                [sim_node, '--ros-args', '-p',
                 f'scene_file:={os.path.join(REPO, "config", "kuka.yaml")}'],
                stdout=logs['sim_node'], stderr=subprocess.STDOUT),
            'hand_guide': subprocess.Popen(
                [sys.executable, '-m', 'moirl_ros.nodes.hand_guide'], cwd=REPO,
                stdout=logs['hand_guide'], stderr=subprocess.STDOUT)}
        context = rclpy.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('bench_hand_guide_probe', context=context)
        states: list[float] = []
        commands: list[float] = []
        latest: dict[str, np.ndarray] = {}

        def on_state(msg) -> None:
            states.append(time.monotonic())
            latest['q'] = np.array(msg.position)

        node.create_subscription(JointState, '/joint_states', on_state, qos)
        node.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                 lambda _m: commands.append(time.monotonic()), qos)
        handles = node.create_publisher(PoseStamped, '/moirl/handle', qos)
        enable = node.create_client(SetBool, '/hand_guide/enable')
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        errors: list[float] = []
        try:
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline and not (
                    latest and enable.service_is_ready()
                    and handles.get_subscription_count() >= 1):
                executor.spin_once(timeout_sec=0.05)
            if not latest or not enable.service_is_ready():
                print('hand_guide vs sim_node: the nodes did not come up in 60 s')
                return
            future = enable.call_async(SetBool.Request(data=True))
            while not future.done():
                executor.spin_once(timeout_sec=0.05)
            pin.framesForwardKinematics(robot.model, data, latest['q'])
            x0 = data.oMf[robot.ee_frame_id].translation.copy()
            msg = PoseStamped()
            msg.header.frame_id = 'world'
            msg.pose.orientation.w = 1.0
            start = time.monotonic() + 1.0           # a second to settle into the loop
            cpu0 = None
            end = start + seconds
            next_handle = time.monotonic()
            while time.monotonic() < end:
                now = time.monotonic()
                if cpu0 is None and now >= start:
                    cpu0 = {name: _cpu_seconds(p.pid) for name, p in procs.items()}
                if now >= next_handle:               # the handle at 50 Hz, like a page
                    angle = SPEED / RADIUS * max(0.0, now - start + 1.0)
                    handle = x0 + RADIUS * np.array([math.cos(angle) - 1.0, math.sin(angle),
                                                     0.0])
                    msg.header.stamp = node.get_clock().now().to_msg()
                    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = \
                        (float(v) for v in handle)
                    handles.publish(msg)
                    next_handle += 0.02
                    if now >= start:
                        pin.framesForwardKinematics(robot.model, data, latest['q'])
                        errors.append(float(np.linalg.norm(
                            data.oMf[robot.ee_frame_id].translation - handle)))
                executor.spin_once(timeout_sec=0.002)
            cpu = {name: (_cpu_seconds(p.pid) - cpu0[name]) / seconds
                   for name, p in procs.items()}
        finally:
            for proc in procs.values():
                proc.send_signal(2)
            for proc in procs.values():
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            summaries = {}
            for name, log in logs.items():
                log.seek(0)
                lines = [line.strip() for line in log if 'stopping after' in line]
                summaries[name] = lines[-1].split(']: ', 1)[-1] if lines else '(no summary)'
                log.close()
    s_win, c_win = _windows(states, start, end), _windows(commands, start, end)
    print(f'hand_guide vs sim_node (250 Hz joint states), handle on a {100 * RADIUS:g} cm '
          f'circle at {SPEED:g} m/s, {len(s_win)} x 1 s windows')
    print(f'  {"":22} | {"median":>7} | {"min":>7}')
    print(f'  {"joint states per s":22} | {statistics.median(s_win):7.1f} | {min(s_win):7.1f}')
    print(f'  {"commands per s":22} | {statistics.median(c_win):7.1f} | {min(c_win):7.1f}')
    print(f'  commands per joint state: {sum(c_win) / max(1.0, sum(s_win)):.3f}')
    print(f'  end effector to handle: median {100 * statistics.median(errors):.1f} cm, max '
          f'{100 * max(errors):.1f} cm')
    print(f'  CPU: sim_node {100 * cpu["sim_node"]:.0f} %, hand_guide '
          f'{100 * cpu["hand_guide"]:.0f} % of a core')
    for name, text in summaries.items():
        print(f'  {name}: {text}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='measuring time against sim_node (s)')
    parser.add_argument('--calls', type=int, default=2000, help='controller calls timed')
    args = parser.parse_args()
    from moirl_ros.ros_domain import use_local_domain
    use_local_domain()
    bench_compute(args.calls)
    bench_node(args.seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
