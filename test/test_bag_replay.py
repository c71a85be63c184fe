"""`moirl replay` and `moirl record` in their own processes, over real DDS, against this node."""

from __future__ import annotations

import contextlib
from pathlib import Path
import statistics
import subprocess
import sys
import time

from moirl_msgs.msg import Demonstration
from moirl_ros import bags
from moirl_ros.msg_utils import message_to_dict
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import serialize_message
from ros_helpers import DISCOVERY_TIMEOUT_S, process, python_module, resume_replay, wait_for
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from support import bag_messages as m
import yaml

JS_TOPIC = '/replay/joint_states'
DEMO_TOPIC = '/replay/demonstration'
N = 51  # joint states per replayed bag
SUPPORT = Path(__file__).resolve().parent / 'support'
#: Recorded spacing per rate: replayed, 20 ms at rate 1 and 10 ms at rate 10. Shorter spacings
#: measure the scheduler of a loaded 2-core machine more than the replay (the bench does 0.4 ms).
STEP_NS = {1.0: 20_000_000, 10.0: 100_000_000}
RELIABLE = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def node():
    rclpy.init()
    node = rclpy.create_node('bag_test')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    node.spin = lambda: executor.spin_once(timeout_sec=0.005)
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.shutdown()


def write_replay_bag(path: Path, step_ns: int) -> list[tuple[int, bytes]]:
    every = step_ns // m.JS_PERIOD_NS
    stream = m.joint_stream(0, every * (N - 1) + 1)[::every]
    with bags.BagWriter(path, storage='mcap') as bag:
        bag.add_topic(JS_TOPIC, bags.JOINT_STATE_TYPE, qos=[bags.JOINT_STATE_QOS])
        bag.add_topic(DEMO_TOPIC, bags.DEMONSTRATION_TYPE, qos=[bags.DEMONSTRATION_QOS])
        for stamp, raw in stream:
            bag.write(JS_TOPIC, raw, stamp)
        bag.write(DEMO_TOPIC, serialize_message(m.demonstration(0)), stream[-1][0] + 1,
                  validate=True)
    return stream


def recorded_s(stream: list[tuple[int, bytes]]) -> float:
    return (stream[-1][0] - stream[0][0]) / 1e9


@pytest.mark.parametrize('rate', [1.0, 10.0])
def test_replay_publishes_the_bag_with_recorded_timing(tmp_path, node, rate):
    path = tmp_path / 'bag'
    stream = write_replay_bag(path, STEP_NS[rate])
    every = STEP_NS[rate] // m.JS_PERIOD_NS
    arrivals: list[tuple[float, JointState]] = []
    demos: list[Demonstration] = []
    subscriptions = [
        node.create_subscription(JointState, JS_TOPIC,
                                 lambda msg: arrivals.append((time.monotonic(), msg)), RELIABLE),
        node.create_subscription(Demonstration, DEMO_TOPIC, demos.append, LATCHED)]
    resume = node.create_client(Trigger, '/moirl_replay/resume')
    log = tmp_path / 'replay.log'
    argv = python_module('moirl_ros.cli', 'replay', str(path), '--rate', str(rate),
                         '--wait-for-subscribers', str(DISCOVERY_TIMEOUT_S), '--start-paused',
                         '--progress', '0.2')
    with process(argv, log_path=log) as replay:
        # Both ends matched (the replay waits for its subscribers, this waits for its
        # publishers), then start it: a message sent before would arrive late, in a burst.
        wait_for(lambda: replay.poll() is None and resume.service_is_ready()
                 and all(s.get_publisher_count() > 0 for s in subscriptions),
                 timeout=DISCOVERY_TIMEOUT_S, what='the replay to be discovered', spin=node.spin)
        resume_replay(resume, log, spin=node.spin)

        def received() -> bool:
            assert replay.poll() in (None, 0), log.read_text()
            return len(arrivals) >= N and len(demos) >= 1

        wait_for(received, timeout=DISCOVERY_TIMEOUT_S + recorded_s(stream) / rate + 5,
                 what='every replayed message', spin=node.spin)
        wait_for(lambda: replay.poll() is not None, timeout=10, what='the replay to end')
    output = log.read_text()
    assert replay.returncode == 0, output
    assert f'sent {N + 1}/{N + 1} messages' in output, output
    assert 'messages, bag time' in output  # progress reports
    assert 'reached no one' not in output, output
    # Field for field (floats exact), in order, nothing dropped or repeated.
    assert len(arrivals) == N and len(demos) == 1
    assert [message_to_dict(msg) for _, msg in arrivals] == \
        [message_to_dict(m.joint_state(0, every * i)) for i in range(N)]
    assert message_to_dict(demos[0]) == message_to_dict(m.demonstration(0))
    # Timing: receive times against recorded times / rate.
    recorded = (np.array([s for s, _ in stream]) - stream[0][0]) / 1e9 / rate
    received_at = np.array([t for t, _ in arrivals]) - arrivals[0][0]
    spacing = np.diff(received_at)
    want = STEP_NS[rate] / 1e9 / rate
    slope = np.polyfit(recorded, received_at, 1)[0]
    print(f'rate {rate:g}: median spacing {statistics.median(spacing) * 1e3:.3f} ms, mean '
          f'{spacing.mean() * 1e3:.3f} ms (recorded / rate {want * 1e3:.3f} ms), fit slope '
          f'{slope:.4f}')
    # Median spacing and the fitted time scale; a mean (the span) would hang on how late the
    # first and last of 51 messages arrive, which is DDS latency, not replay timing.
    assert statistics.median(spacing) == pytest.approx(want, rel=0.05)
    assert slope == pytest.approx(1.0, rel=0.05)


def test_replay_without_subscribers_says_its_messages_reached_no_one(tmp_path):
    """Started before any subscriber (or without waiting for one), a replay beats DDS discovery.

    It says so per topic instead of only 'sent N/N'.
    """
    path = tmp_path / 'bag'
    write_replay_bag(path, STEP_NS[10.0])
    proc = subprocess.run(python_module('moirl_ros.cli', 'replay', str(path), '--rate', '10',
                                        '--progress', '0', '--wait-for-subscribers', '0'),
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert 'subscriber(s) after' not in proc.stderr, proc.stderr   # it did not wait
    assert f'sent {N + 1}/{N + 1} messages' in proc.stdout, proc.stdout
    for topic, count in ((JS_TOPIC, N), (DEMO_TOPIC, 1)):
        assert (f'moirl replay: note: {topic}: {count} message(s) went out before any '
                'subscriber had matched and reached no one; start the subscribers first (the '
                'replay waits --wait-for-subscribers TIMEOUT s for them)') in proc.stderr, \
            proc.stderr


REPLAY_N = 500  # joint states of the bag replayed into a running subscriber


@pytest.mark.parametrize('attempt', [1, 2, 3])
def test_replay_into_a_running_subscriber_delivers_every_message(tmp_path, attempt):
    """The commonest case: the subscriber runs, then `moirl replay BAG` with its defaults.

    Without the default wait for discovery the replay (0.2 s at rate 10) went out before its
    publisher had matched the subscriber: 0 of 500 delivered in 9 of 10 tries
    (bench/bench_replay_discovery.py). Three attempts: it failed in some tries, not all.
    """
    path = tmp_path / 'bag'
    with bags.BagWriter(path, storage='mcap') as bag:
        bag.add_topic(JS_TOPIC, bags.JOINT_STATE_TYPE, qos=[bags.JOINT_STATE_QOS])
        for stamp, raw in m.joint_stream(0, REPLAY_N):
            bag.write(JS_TOPIC, raw, stamp)
    sub_log = tmp_path / 'subscriber.log'

    def received() -> int:
        lines = [line for line in sub_log.read_text().splitlines() if line.startswith('received')]
        return int(lines[-1].split()[1]) if lines else 0

    argv = [sys.executable, str(SUPPORT / 'count_messages.py'), JS_TOPIC]
    with process(argv, log_path=sub_log) as subscriber:
        wait_for(lambda: 'ready' in sub_log.read_text(), timeout=DISCOVERY_TIMEOUT_S,
                 what='the subscriber to subscribe')
        replay = subprocess.run(python_module('moirl_ros.cli', 'replay', str(path), '--rate',
                                              '10', '--progress', '0'),
                                capture_output=True, text=True, timeout=60, check=False)
        assert replay.returncode == 0, replay.stderr
        # The replay ended once every message was acknowledged: the subscriber has them all,
        # its callbacks may still be printing.

        def delivered() -> bool:
            assert subscriber.poll() is None, sub_log.read_text()
            return received() >= REPLAY_N

        with contextlib.suppress(TimeoutError):
            wait_for(delivered, timeout=DISCOVERY_TIMEOUT_S, what='every message')
    print(f'attempt {attempt}: {received()}/{REPLAY_N} delivered; {replay.stderr.strip()}')
    assert f'sent {REPLAY_N}/{REPLAY_N} messages' in replay.stdout, replay.stdout
    assert 'moirl replay: subscribers matched after' in replay.stderr, replay.stderr
    assert 'reached no one' not in replay.stderr, replay.stderr
    assert received() == REPLAY_N, replay.stderr


@pytest.mark.parametrize('wait', ['--wait-for-subscribers', '--start-paused'])
def test_ctrl_c_while_the_replay_waits_ends_it_cleanly(tmp_path, node, wait):
    """Ctrl-C during the wait for subscribers or for ~/resume: exit 0, '(interrupted)'.

    Both waits begin once the replay's publishers exist, which this node sees (a Ctrl-C
    before, while it sets up, ends it with 'moirl replay: interrupted' and status 130).
    """
    import signal
    path = tmp_path / 'bag'
    write_replay_bag(path, STEP_NS[10.0])
    log = tmp_path / 'replay.log'
    extra = ['--wait-for-subscribers', '60', '--subscribers', '5'] if wait != '--start-paused' \
        else ['--start-paused']
    with process(python_module('moirl_ros.cli', 'replay', str(path), *extra),
                 log_path=log) as proc:
        wait_for(lambda: (node.spin(), min(node.count_publishers(JS_TOPIC),
                                           node.count_publishers(DEMO_TOPIC)) >= 1)[1],
                 timeout=DISCOVERY_TIMEOUT_S, what="the replay's publishers")
        if wait == '--start-paused':
            wait_for(lambda: 'paused' in log.read_text(), timeout=10, what='the paused line')
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
    text = log.read_text()
    assert proc.returncode == 0, text
    assert 'Traceback' not in text and '(interrupted)' in text, text


def test_replay_with_clock_drives_a_use_sim_time_node(tmp_path, node):  # noqa: ARG001
    """--clock: the bag time on /clock, so a node with use_sim_time reads the bag's time."""
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    path = tmp_path / 'bag'
    stream = write_replay_bag(path, STEP_NS[10.0])
    # Its own node (the fixture's is not on use_sim_time), in its own executor.
    sim_node = rclpy.create_node('sim_time_reader', parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    executor = SingleThreadedExecutor()
    executor.add_node(sim_node)
    clocks: list[int] = []
    seen: list[int] = []        # what the use_sim_time node's clock said at each /clock

    def on_clock(msg: Clock) -> None:
        clocks.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)
        seen.append(sim_node.get_clock().now().nanoseconds)

    sub = sim_node.create_subscription(  # best effort, as use_sim_time's own subscription
        Clock, '/clock', on_clock,
        QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT))
    resume = sim_node.create_client(Trigger, '/moirl_replay/resume')
    log = tmp_path / 'replay.log'
    argv = python_module('moirl_ros.cli', 'replay', str(path), '--rate', '5', '--clock', '50',
                         '--topics', JS_TOPIC, '--start-paused', '--progress', '0')
    spin = lambda: executor.spin_once(timeout_sec=0.005)  # noqa: E731
    try:
        with process(argv, log_path=log) as replay:
            wait_for(lambda: replay.poll() is None and resume.service_is_ready()
                     and sub.get_publisher_count() > 0,
                     timeout=DISCOVERY_TIMEOUT_S, what='the replay and its /clock', spin=spin)
            resume_replay(resume, log, spin=spin)
            wait_for(lambda: replay.poll() is not None, spin=spin,
                     timeout=recorded_s(stream) / 5 + 10, what='the replay to end')
    finally:
        executor.shutdown(timeout_sec=0)
        sim_node.destroy_node()
    assert replay.returncode == 0, log.read_text()
    assert 'moirl replay: resumed (/moirl_replay/resume called)' in log.read_text()
    bag_s = (np.array(clocks) - stream[0][0]) / 1e9
    # 5 s of bag at rate 5 = 1 s of wall at 50 Hz: about 50 clocks, 0.1 s of bag apart.
    print(f'{len(clocks)} clocks over {bag_s[0]:.3f}..{bag_s[-1]:.3f} s of bag time')
    assert 35 <= len(clocks) <= 55 and np.all(np.diff(bag_s) > 0)
    assert bag_s[0] < 0.2 and bag_s[-1] == pytest.approx(recorded_s(stream), abs=0.2)
    assert statistics.median(np.diff(bag_s)) == pytest.approx(0.1, rel=0.2)
    # The use_sim_time node's clock is the bag's (once its own /clock subscription has the
    # message: it runs in the same executor, so compare with the previous one).
    assert sum(abs(s - c) < 1_000_000 or abs(s - p) < 1_000_000
               for s, c, p in zip(seen[1:], clocks[1:], clocks)) >= len(seen) - 2, (seen, clocks)


def _counts(path: Path) -> dict[str, int]:
    try:
        info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return {}
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def test_record_writes_every_message_it_receives_and_closes_on_ctrl_c(tmp_path, node):
    js_pub = node.create_publisher(JointState, '/rec/joint_states', RELIABLE)
    demo_pub = node.create_publisher(Demonstration, '/rec/demonstration', LATCHED)
    out = tmp_path / 'recorded'
    log = tmp_path / 'record.log'
    argv = python_module('moirl_ros.cli', 'record', str(out), '--topics',
                         '/rec/joint_states', '/rec/demonstration', '--storage', 'sqlite3',
                         '--checkpoint-interval', '0.1')
    with process(argv, log_path=log) as recorder:
        wait_for(lambda: js_pub.get_subscription_count() > 0
                 and demo_pub.get_subscription_count() > 0,
                 timeout=DISCOVERY_TIMEOUT_S, what='the recorder to subscribe', spin=node.spin)
        for j in range(20):
            js_pub.publish(m.joint_state(1, j))
        demo_pub.publish(m.demonstration(1))

        def recorded() -> bool:  # its checkpoints list what it holds
            assert recorder.poll() is None, log.read_text()
            return _counts(out) == {'/rec/joint_states': 20, '/rec/demonstration': 1}

        wait_for(recorded, timeout=15, what='the recorder to write all 21 messages',
                 spin=node.spin)
    output = log.read_text()
    assert recorder.returncode == 0, output
    assert 'wrote 21 messages on 2 topics' in output, output
    info = bags.bag_info(out)
    assert info.notes == () and info.demonstrations == 1  # closed; any Demonstration topic
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data'][bags.STATE_KEY] == bags.STATE_CLOSED and meta['version'] == 9
    topics = {t.name: t for t in info.topics}
    assert topics['/rec/demonstration'].qos[0].durability == bags.QosDurability.TRANSIENT_LOCAL
    assert topics['/rec/joint_states'].qos[0].durability == bags.QosDurability.VOLATILE
    with bags.open_bag(out) as reader:
        js = [bags.message_to_dict(x.message) for x in reader.messages(
            topics=['/rec/joint_states'])]
        assert js == [message_to_dict(m.joint_state(1, j)) for j in range(20)]
    (demo,) = bags.read_demonstrations(out, topic='/rec/demonstration')
    assert bags.message_to_dict(demo) == message_to_dict(m.demonstration(1))


def test_record_names_a_requested_topic_no_publisher_offers(tmp_path, node):
    """--topics with a typo: after ABSENT_NOTE_S the recorder says so, with the near name."""
    from moirl_ros.bag_commands import ABSENT_NOTE_S
    node.create_publisher(JointState, '/rec/joint_states', RELIABLE)
    # Only a subscriber so far: in the graph, but not offered; never suggested for itself.
    node.create_subscription(JointState, '/rec/later', lambda _msg: None, RELIABLE)
    log = tmp_path / 'record.log'
    argv = python_module('moirl_ros.cli', 'record', str(tmp_path / 'typo'), '--topics',
                         '/rec/joint_state', '/rec/later')
    with process(argv, log_path=log):
        wait_for(lambda: log.read_text().count('no publisher of') == 2,
                 timeout=ABSENT_NOTE_S + DISCOVERY_TIMEOUT_S, what='the notes', spin=node.spin)
    text = log.read_text()
    assert ('moirl record: note: no publisher of /rec/joint_state after 10 s; still waiting '
            'for one (did you mean /rec/joint_states?)') in text, text
    assert ('moirl record: note: no publisher of /rec/later after 10 s; still waiting for '
            'one\n') in text, text
