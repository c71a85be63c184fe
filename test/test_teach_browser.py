"""The teaching page in a real browser: Debian's chromium, driven headless by Playwright.

The whole loop runs as ``moirl teach`` starts it (moirl_ros.teach.run.start: sim_node,
hand_guide, demo_recorder, irl_node, mpc_node, teach_ui, each its own process over DDS).
The test loads the page, checks the scene is drawn, clicks Record, drags the handle along
the expert's pose path (on /moirl/handle, as the page's gizmo does) and sees the arm follow,
clicks Stop (the recorder answers), adds the expert's take, clicks Learn, sees CostWeights and
the console change, clicks Execute and sees the arm move; then grabs the arm during the
execution through teach_ui's services and sees it handed over and back.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
import socket
import threading
import time

from geometry_msgs.msg import PoseStamped
from moirl_msgs.msg import CostWeights, Demonstration
from moirl_ros import conversions
from moirl_ros.core.tasks import get_task
from moirl_ros.nodes.qos import DEMONSTRATION_QOS, LATCHED
from moirl_ros.nodes.teach_ui import LOOP_READY, PAGE_READY
from moirl_ros.teach.page import ee_path
from moirl_ros.teach.run import start
from moirl_ros.teach.scripted import drag, expert_handle_path
from moirl_ros.teaching_demo import Processes, ROOT
import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message
from ros_helpers import wait_for
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

CHROMIUM = Path(os.environ.get('MOIRL_CHROMIUM', '/usr/bin/chromium'))
#: Chromium's own connections stay off: this machine's network is closed (STACK.md).
CHROMIUM_ARGS = ['--no-sandbox', '--disable-background-networking', '--disable-component-update',
                 '--disable-sync', '--no-first-run']
#: Software WebGL draws its first frame 3 s after the page loads, slower under load.
PAGE_TIMEOUT_S = 60.0
LEARN_TIMEOUT_S = 90.0
#: The scripted take: the expert's path in 8 s, a person's pace (docs/design/hand_guide.md).
DRAG_S = 8.0
#: A click waits for the page's main thread, busy drawing while the loop learns.
CLICK_TIMEOUT_S = 90.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Observer:
    """The test's ROS side: the arm's state, takes and weights; the handle; teach_ui's services."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('teach_browser_test', context=self.context)
        self.lock = threading.Lock()
        self.q: np.ndarray | None = None
        self._state_due = 0.0
        self.takes: list[Demonstration] = []
        self.weights: list[CostWeights] = []
        n = self.node
        n.create_subscription(JointState, '/joint_states', self._on_state, 1, raw=True)
        n.create_subscription(Demonstration, '/moirl/demonstration',
                              lambda m: self._add(self.takes, m), DEMONSTRATION_QOS)
        n.create_subscription(CostWeights, '/moirl/weights',
                              lambda m: self._add(self.weights, m), LATCHED)
        self.handle = n.create_publisher(PoseStamped, '/moirl/handle', 1)
        self.takes_pub = n.create_publisher(Demonstration, '/moirl/demonstration',
                                            DEMONSTRATION_QOS)
        self.services = {name: n.create_client(Trigger, f'/teach_ui/{name}')
                         for name in ('grab', 'release')}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_state(self, data: bytes) -> None:
        # Raw, decoded 50 times a second: decoding all 250 took CPU the loop needs.
        now = time.monotonic()
        if now < self._state_due:
            return
        self._state_due = now + 0.02
        q = conversions.joint_state_arrays(deserialize_message(data, JointState),
                                           require_velocity=False).position
        with self.lock:
            self.q = q

    def _add(self, where: list, msg) -> None:
        with self.lock:
            where.append(msg)

    def move_handle(self, position: np.ndarray, wxyz: np.ndarray | None = None) -> None:
        self.handle.publish(conversions.handle_to_msg(
            position, wxyz, frame_id='world', stamp=self.node.get_clock().now().to_msg()))

    def call(self, name: str) -> Trigger.Response:
        client = self.services[name]
        assert client.wait_for_service(timeout_sec=15.0), f'/teach_ui/{name} not found'
        done = threading.Event()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(15.0), f'/teach_ui/{name} did not answer'
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture(scope='module')
def loop(tmp_path_factory):
    """Run the teaching loop as moirl teach does, the page on a free port; and an observer."""
    run_dir = tmp_path_factory.mktemp('teach')
    (run_dir / 'logs').mkdir()
    processes = Processes(run_dir / 'logs')
    port = free_port()
    observer = None
    try:
        start(processes, run_dir=run_dir, scene_file=ROOT / 'config' / 'kuka.yaml',
              host='127.0.0.1', port=port)
        observer = Observer()
        for line, what in ((PAGE_READY, 'the page'), (LOOP_READY, 'every node of the loop')):
            wait_for(lambda line=line: processes.check() or processes.logged('ui', line),
                     timeout=PAGE_TIMEOUT_S, what=what)
        yield processes, observer, f'http://127.0.0.1:{port}'
    finally:
        if observer is not None:
            observer.close()
        processes.stop_all()


@pytest.fixture(scope='module')
def page(loop):
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        pytest.fail(f"{CHROMIUM} not found: make test installs Debian's chromium "
                    '(apt-get install chromium), or set MOIRL_CHROMIUM')
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), headless=True,
                                             args=CHROMIUM_ARGS)
        try:
            # Small: software WebGL shares the 2 cores with the loop it shows.
            tab = browser.new_page(viewport={'width': 960, 'height': 640})
            tab.set_default_timeout(1e3 * CLICK_TIMEOUT_S)
            tab.goto(loop[2])
            yield tab
        finally:
            browser.close()


def scene_pixels(png: bytes) -> tuple[float, float]:
    """Fractions of a screenshot's pixels in the boxes' red and in the arm's grey."""
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert('RGB')).astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    red = (r > 120) & (r - g > 50) & (r - b > 50)
    grey = (abs(r - g) < 12) & (abs(g - b) < 12) & (r > 40) & (r < 200)
    return float(red.mean()), float(grey.mean())


def wait_in_page(page, predicate, *, timeout: float, what: str) -> None:
    """Wait for ``predicate`` while Playwright delivers the page's events (STACK.md)."""
    wait_for(predicate, timeout=timeout, what=what, spin=lambda: page.wait_for_timeout(100))


def drag_in_background(page, observer, times: np.ndarray, points: np.ndarray,
                       turns: np.ndarray | None = None) -> None:
    """Drag the handle on its own thread, on time, while the page gets its events."""
    thread = threading.Thread(target=drag, args=(observer.move_handle, times, points, turns))
    thread.start()
    wait_in_page(page, lambda: not thread.is_alive(), timeout=times[-1] + 30.0,
                 what='the drag')


def test_a_person_teaches_the_arm_through_the_page(loop, page, tmp_path):
    processes, observer, _ = loop
    task = get_task('kuka')
    # The scene is drawn: the boxes (red) and the arm (grey: the simulator holds it).
    shot = {}

    def drawn() -> bool:
        shot['png'] = page.screenshot()
        red, grey = scene_pixels(shot['png'])
        return red > 0.002 and grey > 0.002
    wait_in_page(page, drawn, timeout=PAGE_TIMEOUT_S, what='the scene drawn in the page')
    (tmp_path / 'page.png').write_bytes(shot['png'])

    page.get_by_role('button', name='Record').click()
    wait_in_page(page, lambda: processes.logged('recorder', 'recording started'),
                 timeout=15, what='the recorder to record')
    wait_in_page(page, lambda: processes.logged('guide', 'enabled'), timeout=15,
                 what='the hand-guiding controller to take the arm')
    with observer.lock:
        q0 = observer.q.copy()
    times, points, turns = expert_handle_path(task, duration_s=DRAG_S)
    drag_in_background(page, observer, times, points, turns)
    with observer.lock:
        moved = np.abs(observer.q - q0).max()
    assert moved > 0.2, f'the handle moved the arm by only {moved:.3f} rad'
    page.get_by_role('button', name='Stop').click()
    # The recorder answers: the take is published, or refused saying why (a hand-guided take
    # that left the joint limits; how good the taught takes are is bench/bench_teach.py's).
    wait_in_page(page, lambda: processes.logged('ui', '/demo_recorder/stop:'), timeout=30,
                 what="the recorder's answer to Stop")
    # The expert's take, as a second teacher would give it, so that what follows does not
    # hang on the quality of the scripted drag.
    expert = conversions.demonstration_to_msg(
        task.demonstration(), scene_msg=conversions.scene_to_msg(task.scene),
        joint_names=task.robot.joint_names, demo_id='expert-0001')
    observer.takes_pub.publish(expert)
    wait_in_page(page, lambda: any(t.id == 'expert-0001' for t in observer.takes), timeout=15,
                 what='the expert take on /moirl/demonstration')

    page.get_by_role('button', name='Learn').click()
    wait_in_page(page, lambda: any(w.source == CostWeights.SOURCE_IRL for w in observer.weights),
                 timeout=LEARN_TIMEOUT_S, what='learned weights on /moirl/weights')
    console = page.get_by_text('after take')
    wait_in_page(page, lambda: console.count() > 0, timeout=15,
                 what='the console to show the learned weights')
    assert 'version' in console.first.inner_text()

    with observer.lock:
        before = observer.q.copy()
    page.get_by_role('button', name='Execute').click()
    start_q = task.x0[:task.robot.nq]

    def executing() -> bool:
        with observer.lock:
            q = observer.q
        return np.abs(q - start_q).max() > 0.1 and np.abs(q - before).max() > 0.1
    # Back at the start (the MPC moves it at once), then away from it under the MPC.
    wait_in_page(page, lambda: processes.logged('sim', 'reset to the start of scene'),
                 timeout=15, what='the arm back at the start')
    wait_in_page(page, executing, timeout=30, what='the MPC to move the arm')
    assert processes.logged('mpc', 'enabled: the task restarts')


def test_a_correction_hands_the_arm_over_and_back(loop, page):
    """Grab during Execute: the MPC lets go, the take is recorded; let go: the MPC takes over."""
    processes, observer, _ = loop
    answer = observer.call('grab')
    assert answer.success, answer.message
    wait_in_page(page, lambda: page.get_by_text('correction').count() > 0, timeout=15,
                 what='the page to say the person has the arm')
    with observer.lock:
        q = observer.q.copy()
    robot = get_task('kuka').robot
    here = ee_path(robot, pin.Data(robot.model), q[None])[0]
    drag_in_background(page, observer, np.array([0.0, 1.0]),
                       np.stack([here, here + np.array([0.0, 0.0, 0.08])]))
    n_stops = processes.log_dir.joinpath('ui.log').read_text().count('/demo_recorder/stop:')
    answer = observer.call('release')
    assert answer.success, answer.message
    wait_in_page(page, lambda: processes.log_dir.joinpath('ui.log').read_text().count(
        '/demo_recorder/stop:') > n_stops, timeout=30, what="the recorder's answer")
    wait_in_page(page, lambda: processes.log_dir.joinpath('mpc.log').read_text().count(
        'enabled: the task restarts') >= 2, timeout=15, what='the MPC to take the arm back')
