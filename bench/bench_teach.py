"""Teaching through the page, timed: the whole loop on this machine, as ``moirl teach`` runs it.

One run: sim_node, hand_guide, demo_recorder, irl_node, mpc_node and teach_ui as processes,
and (unless --no-browser) headless chromium showing the page. A scripted teacher records one
take by dragging the handle along the expert's path, learns, executes, then corrects the
execution ``--corrections`` times (grab, push the handle 8 cm up, let go). Printed side by
side: the page's frame rate (teach_ui's /diagnostics) and the websocket messages the browser
received per second, the MPC's rate (its /diagnostics), the hand-guiding controller's rate
(commands per second while it holds the arm) against the joint-state rate, the time from
the end of each correction to the MPC acting on new weights, and whether the cost learned
from the taught take is usable (moirl_ros.core.irl.metrics.usable: the learned cost's cold
rollout reaches the goal without collision at a cost ratio below 1.1 under the hidden
expert weights).

    python bench/bench_teach.py [--corrections 5] [--no-browser] [--json out.json]

Targets (docs/teaching.md#speed): page >= 30 Hz, MPC >= 100 Hz, hand guide >= 250 Hz,
correction -> MPC on new weights <= 1 s median, the taught cost usable.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import queue
import statistics
import sys
import tempfile
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from moirl_msgs.msg import CostWeights, Demonstration, IrlStatus
from moirl_ros import conversions
from moirl_ros.core.irl import metrics
from moirl_ros.core.tasks import get_task
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED, STATUS_QOS
from moirl_ros.nodes.teach_ui import LOOP_READY
from moirl_ros.ros_domain import use_local_domain, use_udp_loopback
from moirl_ros.teach.page import ee_path
from moirl_ros.teach.run import start, wait_for_page
from moirl_ros.teach.scripted import drag, expert_handle_path
from moirl_ros.teaching_demo import Processes, ROOT
import numpy as np
import pinocchio as pin
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

CHROMIUM = '/usr/bin/chromium'
CHROMIUM_ARGS = ['--no-sandbox', '--disable-background-networking', '--disable-component-update',
                 '--disable-sync', '--no-first-run']
#: Correction push: up by this (m), over this time (s).
PUSH_M, PUSH_S = 0.08, 0.7
#: The scripted take: the expert's path in 8 s, a person's pace (docs/design/hand_guide.md).
DRAG_S = 8.0


class Bench:
    """The bench's ROS side: counts, the latest state, takes, weights, diagnostics."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        n = self.node = rclpy.create_node('bench_teach', context=self.context)
        self.lock = threading.Lock()
        self.q = None
        self._state_due = 0.0
        self.counts = {'states': 0, 'commands': 0}
        self.takes, self.weights, self.status = [], [], []
        self.diagnostics: dict[str, list[dict]] = {}
        n.create_subscription(JointState, '/joint_states', self._on_state, 10, raw=True)
        n.create_subscription(Float64MultiArray, '/effort_controller/commands',
                              lambda _m: self._count('commands'), 10, raw=True)
        n.create_subscription(Demonstration, '/moirl/demonstration',
                              lambda m: self._add(self.takes, m), DEMONSTRATION_QOS)
        n.create_subscription(CostWeights, '/moirl/weights', lambda m: self._add(self.weights, m),
                              LATCHED)
        n.create_subscription(IrlStatus, '/moirl/irl_status', lambda m: self._add(self.status, m),
                              STATUS_QOS)
        n.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.handle = n.create_publisher(PoseStamped, '/moirl/handle', 1)
        self.clients = {name: n.create_client(Trigger, f'/teach_ui/{name}') for name in
                        ('record', 'stop', 'learn', 'execute', 'grab', 'release')}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def _on_state(self, data: bytes):
        # Raw, counted; decoded 50 times a second: decoding all 250 took CPU the loop needs.
        with self.lock:
            self.counts['states'] += 1
        now = time.monotonic()
        if now < self._state_due:
            return
        self._state_due = now + 0.02
        q = conversions.joint_state_arrays(deserialize_message(data, JointState),
                                           require_velocity=False).position
        with self.lock:
            self.q = q

    def _count(self, name):
        with self.lock:
            self.counts[name] += 1

    def _add(self, where, msg):
        with self.lock:
            where.append(msg)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            with self.lock:
                self.diagnostics.setdefault(status.name, []).append(
                    {kv.key: kv.value for kv in status.values})

    def move_handle(self, position, wxyz=None):
        self.handle.publish(conversions.handle_to_msg(
            position, wxyz, frame_id='world', stamp=self.node.get_clock().now().to_msg()))

    def call(self, name):
        client = self.clients[name]
        if not client.wait_for_service(timeout_sec=15.0):
            raise RuntimeError(f'/teach_ui/{name} not found')
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(15.0):
            raise RuntimeError(f'/teach_ui/{name} did not answer')
        answer = future.result()
        if not answer.success:
            raise RuntimeError(f'/teach_ui/{name}: {answer.message}')

    def rates(self, seconds: float) -> dict[str, float]:
        """Joint states and commands per second over the next ``seconds``."""
        with self.lock:
            before = dict(self.counts)
        time.sleep(seconds)
        with self.lock:
            return {k: (self.counts[k] - before[k]) / seconds for k in before}

    def diagnostic(self, name_part: str, key: str, since: int = 0) -> list[float]:
        with self.lock:
            return [float(d[key]) for name, ds in self.diagnostics.items() if name_part in name
                    for d in ds[since:] if key in d]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def wait(predicate, *, timeout: float, what: str, processes: Processes):
    end = time.monotonic() + timeout
    while not predicate():
        processes.check()
        if time.monotonic() > end:
            raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(0.05)


class Browser:
    """Headless chromium showing the page, on its own thread.

    Attributes:
        received: monotonic times of the websocket messages the page received.
    """

    def __init__(self, url: str, *, enabled: bool):
        self.received: list[float] = []
        self._shots: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._thread = None
        if enabled:
            ready = threading.Event()
            self._thread = threading.Thread(target=self._run, args=(url, ready), daemon=True)
            self._thread.start()
            ready.wait(60)

    def _run(self, url: str, ready: threading.Event) -> None:
        from playwright.sync_api import sync_playwright
        with sync_playwright() as p:   # its sync API delivers events only inside its calls
            b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
            page = b.new_page(viewport={'width': 1280, 'height': 800})
            page.on('websocket', lambda ws: ws.on(
                'framereceived', lambda _f: self.received.append(time.monotonic())))
            page.goto(url)
            ready.set()
            while not self._stop.is_set():
                page.wait_for_timeout(200)
                while not self._shots.empty():
                    path, done = self._shots.get()
                    page.screenshot(path=str(path))
                    done.set()
            b.close()

    def screenshot(self, path: pathlib.Path | None) -> None:
        """Save what the page shows to ``path`` (nothing without a browser or a path)."""
        if self._thread is None or path is None:
            return
        done = threading.Event()
        self._shots.put((path, done))
        done.wait(120)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--corrections', type=int, default=5)
    parser.add_argument('--no-browser', action='store_true')
    parser.add_argument('--port', type=int, default=8765)
    parser.add_argument('--json', type=pathlib.Path)
    parser.add_argument('--screenshots', type=pathlib.Path, metavar='DIR',
                        help='save the page at each step of the session to DIR/teach_*.png')
    args = parser.parse_args(argv)
    use_udp_loopback()
    use_local_domain()
    task = get_task('kuka')
    robot = task.robot
    data = pin.Data(robot.model)
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = pathlib.Path(tmp)
        (run_dir / 'logs').mkdir()
        processes = Processes(run_dir / 'logs')
        bench = None
        try:
            start(processes, run_dir=run_dir, scene_file=ROOT / 'config' / 'kuka.yaml',
                  host='127.0.0.1', port=args.port)
            bench = Bench()
            wait_for_page(processes)
            wait(lambda: processes.logged('ui', LOOP_READY), timeout=60, what='the loop',
                 processes=processes)
            view = Browser(f'http://127.0.0.1:{args.port}', enabled=not args.no_browser)
            ws = view.received

            def shot(name):
                view.screenshot(args.screenshots and args.screenshots / f'teach_{name}.png')
            try:
                time.sleep(3.0)   # the first frames in software WebGL
                # The take: the handle along the expert's path over 2 s.
                bench.call('record')
                times, points, turns = expert_handle_path(task, duration_s=DRAG_S)
                rates: list[dict] = []
                thread = threading.Thread(target=lambda: rates.append(bench.rates(1.5)))
                thread.start()
                half = len(times) // 2
                drag(bench.move_handle, times[:half], points[:half], turns[:half], hold_s=0.0)
                shot('record')
                drag(bench.move_handle, times[half:] - times[half], points[half:], turns[half:])
                thread.join()
                out['guide_commands_hz'] = rates[0]['commands']
                out['joint_states_hz'] = rates[0]['states']
                print(f"during the take: {out['guide_commands_hz']:.0f} commands/s, "
                      f"{out['joint_states_hz']:.0f} joint states/s", flush=True)
                bench.call('stop')
                wait(lambda: bench.takes, timeout=15, what='the take', processes=processes)
                t_take = time.monotonic()
                wait(lambda: bench.status and bench.status[-1].finished, timeout=120,
                     what='learning to finish', processes=processes)
                out['learning_s'] = time.monotonic() - t_take
                shot('learned')
                final = conversions.weights_from_msg(bench.weights[-1])
                w = np.array([final[f] for f in task.feature_names])
                ocp = task.make_ocp()
                run = metrics.rollout(task, ocp, w, task.x0)
                ratio = metrics.cost_ratio(ocp, task.expert_weights, run.trajectory,
                                           task.demonstration())
                out['taught_cost_ratio'] = ratio
                out['taught_goal_mm'] = 1e3 * run.goal_distance
                out['taught_usable'] = metrics.usable(run, ratio)
                # Execute: page and MPC rates while the MPC drives the arm.
                n_mpc = len(bench.diagnostic('mpc_node', 'rate_hz'))
                n_page = len(bench.diagnostic('teach_ui', 'frames_per_s'))
                bench.call('execute')
                ws_before, t0 = len(ws), time.monotonic()
                time.sleep(2.0)
                shot('execute')
                time.sleep(2.0)
                out['browser_messages_hz'] = (len(ws) - ws_before) / (time.monotonic() - t0) \
                    if not args.no_browser else None
                out['mpc_hz'] = bench.diagnostic('mpc_node', 'rate_hz', n_mpc)[1:]
                out['page_hz'] = bench.diagnostic('teach_ui', 'frames_per_s', n_page)[1:]
                # Corrections.
                latencies = []
                for i in range(args.corrections):
                    bench.call('execute')
                    time.sleep(0.6)
                    with bench.lock:
                        q = bench.q.copy()
                    here = ee_path(robot, data, q[None])[0]
                    n_lines = _count_lines(processes, 'ui', 'correction -> MPC on new weights:')
                    bench.call('grab')
                    drag(bench.move_handle, np.array([0.0, PUSH_S]),
                         np.stack([here, here + [0.0, 0.0, PUSH_M]]), hold_s=0.2)
                    if i == 0:
                        shot('correction')
                    bench.call('release')
                    try:
                        wait(lambda: _count_lines(processes, 'ui', 'correction -> MPC on new '
                                                  'weights:') > n_lines,
                             timeout=30, what=f'correction {i + 1} to reach the MPC',
                             processes=processes)
                        latencies.append(_last_latency(processes))
                    except RuntimeError as exc:
                        print(f'correction {i + 1}: {exc}', flush=True)
                    wait(lambda: bench.status and bench.status[-1].finished, timeout=120,
                         what='learning to finish', processes=processes)
                out['correction_latency_s'] = latencies
            finally:
                view.close()
        except BaseException:
            for log in sorted((run_dir / 'logs').glob('*.log')):   # what went wrong
                tail = log.read_text(errors='replace').strip().splitlines()[-4:]
                print(f'--- {log.name}\n' + '\n'.join(line[:300] for line in tail))
            raise
        finally:
            if bench is not None:
                bench.close()
            processes.stop_all()
    _print(out, browser_on=not args.no_browser)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=float))
    return 0


def _count_lines(processes: Processes, name: str, text: str) -> int:
    path = processes.log_dir / f'{name}.log'
    return path.read_text(errors='replace').count(text) if path.exists() else 0


def _last_latency(processes: Processes) -> float:
    text = (processes.log_dir / 'ui.log').read_text(errors='replace')
    line = text.rsplit('correction -> MPC on new weights:', 1)[1].split('\n', 1)[0]
    return float(line.split()[0])


def _fmt(values) -> str:
    if not values:
        return 'none'
    return (f'median {statistics.median(values):.1f} '
            f'(range {min(values):.1f}-{max(values):.1f}, n {len(values)})')


def _print(out: dict, *, browser_on: bool) -> None:
    lat = out.get('correction_latency_s') or []
    rows = [
        ('page frames/s (teach_ui)', _fmt(out.get('page_hz')), '>= 30'),
        ('browser websocket msgs/s', f"{out['browser_messages_hz']:.1f}" if browser_on and
         out.get('browser_messages_hz') is not None else 'no browser', ''),
        ('MPC rate (Hz)', _fmt(out.get('mpc_hz')), '>= 100'),
        ('hand guide commands/s', f"{out.get('guide_commands_hz', 0):.0f} (joint states "
         f"{out.get('joint_states_hz', 0):.0f}/s)", '>= 250'),
        ('correction -> MPC new weights (s)',
         f'median {statistics.median(lat):.2f} (range {min(lat):.2f}-{max(lat):.2f}, n '
         f'{len(lat)})' if lat else 'none', '<= 1.0 median'),
        ('taught take: cost usable', f"{out.get('taught_usable')} (ratio "
         f"{out.get('taught_cost_ratio', float('nan')):.3f}, goal "
         f"{out.get('taught_goal_mm', float('nan')):.1f} mm)", 'yes'),
        ('learning after the take (s)', f"{out.get('learning_s', float('nan')):.2f}", ''),
    ]
    width = max(len(r[0]) for r in rows)
    print(f'\n{"figure":<{width}}  {"measured":<48}  target')
    for name, value, target in rows:
        print(f'{name:<{width}}  {value:<48}  {target}')


if __name__ == '__main__':
    sys.exit(main())
