"""``moirl replay``, ``moirl record`` and ``moirl bag info``: the ROS side of moirl_ros.bags.

``replay`` publishes a bag's raw CDR bytes on their topics at the recorded times scaled by
``--rate`` (publishers of the right rclpy type accept raw bytes, so nothing is re-serialised);
``record`` subscribes raw to topics found in the ROS graph and writes them to a bag until
Ctrl-C. Both also read and write bags of a real ``ros2 bag`` (MCAP and sqlite3).

:func:`register_commands` adds the three subcommands to an argparse subparsers object; each sets
``func`` (returning the exit code) and raises :class:`~moirl_ros.core.errors.MoirlError` with a
one-line message on bad input; ``moirl`` (moirl_ros.cli) is their only entry point.
rclpy is imported only by the commands that need it, so ``bag info`` works without ROS.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import importlib
import sys
import time
from typing import Any, TYPE_CHECKING
import warnings

from moirl_ros import bags
from moirl_ros.argtypes import nonnegative_float, positive_float, positive_int
from moirl_ros.core.errors import BagError, BagTopicError

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

#: Topics every node has; recording them by default would only add noise.
NOISE_TOPICS = frozenset({'/rosout', '/parameter_events'})
#: How long a replay waits by default, before its first message, for DDS discovery to match
#: its publishers with the subscribers already running (s; ``--wait-for-subscribers``). On
#: this project's loaded 2-core machine a publisher matched a running subscriber after
#: 0.04-3.0 s (20 tries; bench/bench_replay_discovery.py prints the replay's own figures).
DEFAULT_SUBSCRIBER_WAIT_S = 5.0
#: How long a replay waits at its end for subscribers to acknowledge reliable messages.
ACK_TIMEOUT_S = 5.0
#: moirl record --topics: after this long, name each topic no publisher has offered yet
#: (longer than the teaching demo takes to start the nodes it records: about 6 s here).
ABSENT_NOTE_S = 10.0
#: ``moirl replay --clock`` without a rate: the nodes' control rate (ros2 bag play: 40 Hz).
DEFAULT_CLOCK_HZ = 100.0
CLOCK_TOPIC = '/clock'


# ------------------------------------------------------------------------------- argparse
def register_commands(subparsers: Any) -> None:
    """Add ``replay``, ``record`` and ``bag`` (with ``info``) to an argparse subparsers object."""
    p = subparsers.add_parser(
        'replay', help='publish a bag on its topics with the recorded timing',
        description='Publish the messages of a rosbag2 bag (MCAP or sqlite3, e.g. from '
        '`ros2 bag record` or `moirl record`) on their topics, at the recorded times scaled '
        'by --rate. Topics whose message type is not installed are skipped with a note. '
        'Before the first message it waits (by default up to '
        f'{DEFAULT_SUBSCRIBER_WAIT_S:g} s) until DDS discovery has matched a subscriber on '
        'every topic: see --wait-for-subscribers.')
    p.add_argument('bag', help='bag directory (or a .mcap / .db3 file)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    p.add_argument('--rate', type=positive_float, default=1.0,
                   help='speed factor, e.g. 10 for ten times faster (default 1)')
    p.add_argument('--start', type=nonnegative_float, default=0.0, metavar='S',
                   help='start S seconds into the bag (default 0)')
    p.add_argument('--loop', action='store_true', help='start over at the end, until Ctrl-C')
    p.add_argument('--wait-for-subscribers', type=nonnegative_float,
                   default=DEFAULT_SUBSCRIBER_WAIT_S, metavar='TIMEOUT',
                   help='before the first message, wait up to TIMEOUT s (default '
                   f'{DEFAULT_SUBSCRIBER_WAIT_S:g}) until every replayed topic has --subscribers '
                   'matched subscribers, then replay at once: DDS discovery takes a while '
                   '(up to 3 s measured here) to match the replay with subscribers that '
                   'already run, and what goes out before reaches no one. A topic nobody '
                   'subscribes to delays the start by TIMEOUT (noted); 0: do not wait')
    p.add_argument('--subscribers', type=positive_int, default=1, metavar='N',
                   help='how many subscribers per topic --wait-for-subscribers waits for '
                   '(default 1; give the number of nodes that subscribe to a topic, so the '
                   'replay does not start once the first of them has matched)')
    p.add_argument('--start-paused', action='store_true',
                   help='after that, wait until the ~/resume service (std_srvs/Trigger, '
                   '/moirl_replay/resume) is called, e.g. once the subscribers see the topics')
    p.add_argument('--progress', type=nonnegative_float, default=1.0, metavar='SECONDS',
                   help='report progress every SECONDS (default 1; 0: never)')
    p.add_argument('--clock', type=positive_float, nargs='?', const=DEFAULT_CLOCK_HZ, default=None,
                   metavar='HZ',
                   help='also publish the bag time on /clock (rosgraph_msgs/Clock) at HZ '
                   f'(default {DEFAULT_CLOCK_HZ:g}), like ros2 bag play --clock: nodes run '
                   'with use_sim_time:=true then follow the bag, at --rate')
    p.set_defaults(func=cmd_replay)

    p = subparsers.add_parser(
        'record', help='record topics to a bag until Ctrl-C',
        description='Subscribe to topics (types from the ROS graph) and write every message '
        'to a new rosbag2 bag until Ctrl-C. Checkpoints keep all but the last second if the '
        'recorder is killed.')
    p.add_argument('out', help='bag directory to create (must not exist)')
    p.add_argument('--topics', nargs='+', metavar='TOPIC',
                   help='topics to record (default: every topic, as they appear)')
    p.add_argument('--storage', choices=bags.STORAGES, default='mcap',
                   help='storage plugin (default mcap)')
    p.add_argument('--checkpoint-interval', type=positive_float, default=1.0,
                   metavar='SECONDS',
                   help='make what was recorded durable every SECONDS (default 1)')
    p.set_defaults(func=cmd_record)

    p = subparsers.add_parser('bag', help='inspect bags', description='Inspect rosbag2 bags.')
    sub = p.add_subparsers(dest='bag_command', metavar='VERB')
    sub.required = True
    info = sub.add_parser('info', help='topics, types, counts, duration, demonstrations',
                          description='Print the topics, types, message counts, duration and '
                          'number of demonstrations of a bag, and what was cut if its writer '
                          'died.')
    info.add_argument('bag', help='bag directory (or a .mcap / .db3 file)')
    info.set_defaults(func=cmd_bag_info)


def cmd_bag_info(args: argparse.Namespace) -> int:
    """``moirl bag info BAG``."""
    print(bags.bag_info(args.bag).format())
    return 0


# ------------------------------------------------------------------------------- replay
def message_class(msgtype: str) -> type | None:
    """Return the rclpy message class of 'pkg/msg/Name', or None when it is not installed."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        return None
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError):  # AttributeError: an empty namespace package
        return None


def publisher_qos(topic: bags.BagTopic) -> QoSProfile:
    """Return the QoS a replay publishes ``topic`` with: what it was recorded with, or latched.

    Without a recorded profile it is RELIABLE + TRANSIENT_LOCAL, which every subscriber
    accepts (irl_node's latched demonstration subscription needs it).
    """
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    profiles = topic.qos
    best_effort = bool(profiles) and any(
        p.reliability == bags.QosReliability.BEST_EFFORT for p in profiles)
    latched = not profiles or all(
        p.durability == bags.QosDurability.TRANSIENT_LOCAL for p in profiles)
    recorded_depth = max((p.depth for p in profiles), default=0)
    # Latched: keep the recorded depth, a late joiner gets that much history; rosbag2 (and
    # this project's recorder) store depth 0 = unknown, then 100 as irl_node's demonstrations
    # subscription. Volatile: deep enough that a fast replay never overwrites a sample first.
    depth = (recorded_depth or 100) if latched else max(recorded_depth, 1000)
    return QoSProfile(
        depth=depth,
        reliability=(QoSReliabilityPolicy.BEST_EFFORT if best_effort
                     else QoSReliabilityPolicy.RELIABLE),
        durability=(QoSDurabilityPolicy.TRANSIENT_LOCAL if latched
                    else QoSDurabilityPolicy.VOLATILE))


def cmd_replay(args: argparse.Namespace) -> int:
    """``moirl replay BAG [--topics ...] [--rate R] [--start S] [--loop]``."""
    # --rate, --start, --clock and the waits are checked by argparse (moirl_ros.argtypes).
    reader = _open_noting(args.bag)
    with reader:
        if args.start > reader.duration_s:
            raise BagError(f'{reader.path}: --start {args.start:g} s is past the end of the '
                           f'bag ({reader.duration_s:.3f} s long)')
        wanted = list(reader.topics) if not args.topics else args.topics
        if missing := [t for t in wanted if t not in reader.topics]:
            raise BagTopicError(f'{reader.path}: no topic {", ".join(missing)} in the bag (it '
                                f'has {", ".join(sorted(reader.topics)) or "none"})')
        classes: dict[str, type] = {}
        for name in wanted:
            topic = reader.topics[name]
            cls = message_class(topic.msgtype)
            if cls is None:
                print(f'moirl replay: note: skipping {name} ({topic.msgtype}, {topic.count} '
                      'messages): message type not installed here', file=sys.stderr)
            else:
                classes[name] = cls
        if not classes:
            raise BagTopicError(f'{reader.path}: nothing to replay: no topic of an installed '
                                'message type')
        stats = replay_bag(reader, classes, rate=args.rate, start_s=args.start, loop=args.loop,
                           wait_for_subscribers_s=args.wait_for_subscribers,
                           min_subscribers=args.subscribers,
                           start_paused=args.start_paused, progress_interval_s=args.progress,
                           clock_hz=args.clock)
    print(f'moirl replay: {stats.format()}', flush=True)
    return 0


def replay_bag(reader: bags.BagReader, classes: dict[str, type], *, rate: float = 1.0,
               start_s: float = 0.0, loop: bool = False,
               wait_for_subscribers_s: float = DEFAULT_SUBSCRIBER_WAIT_S,
               min_subscribers: int = 1,
               start_paused: bool = False, progress_interval_s: float = 1.0,
               clock_hz: float | None = None,
               node_name: str = 'moirl_replay') -> bags.ReplayStats:
    """Publish the topics in ``classes`` (topic -> rclpy message class) of an open bag.

    With ``clock_hz`` the bag time also goes out on /clock at that rate (best effort, depth 1,
    as the subscriber of use_sim_time expects).

    Initialises rclpy (and shuts it down) unless it already is; Ctrl-C ends the replay cleanly.
    Before the first message it waits up to ``wait_for_subscribers_s`` (0: not at all) until
    every topic has ``min_subscribers`` matched subscribers: DDS discovery matches the
    publishers with subscribers that already run only after a while, and a message sent
    before reaches no one.
    ``start_paused`` waits for a call of the node's ``~/resume`` service (std_srvs/Trigger):
    a subscriber that sees the publisher calls it, so no message goes out before both ends of
    every topic have matched (DDS discovery is not symmetric in time).
    """
    import rclpy

    owns_context = not rclpy.ok()
    if owns_context:
        rclpy.init()
    node = rclpy.create_node(node_name)
    try:
        publishers = {name: node.create_publisher(cls, name, publisher_qos(reader.topics[name]))
                      for name, cls in classes.items()}
        # Before any wait, so a paused replay's /clock is discovered with its topics.
        publish_time = None if clock_hz is None else _clock_publisher(node)
        # Ctrl-C during either wait ends the replay before its first message.
        interrupted = bags.ReplayStats(0, 0, 0, 0.0, 0.0, 0.0, 0.0, True)
        if wait_for_subscribers_s > 0 and not _wait_for_subscribers(
                publishers, wait_for_subscribers_s, min_subscribers):
            return interrupted
        if start_paused and not _wait_for_resume(node):
            return interrupted

        unmatched = dict.fromkeys(publishers, 0)  # messages sent while no subscriber matched

        def publish(msg: bags.BagMessage) -> None:
            publisher = publishers[msg.topic]
            if _unless_shut_down(publisher.get_subscription_count) == 0:
                unmatched[msg.topic] += 1
            _unless_shut_down(publisher.publish, bytes(msg.raw))

        def report(p: bags.ReplayProgress) -> None:
            print(f'moirl replay: {p.sent}/{p.total} messages, bag time {p.bag_time_s:.1f}/'
                  f'{p.bag_duration_s:.1f} s' + (f', loop {p.loop}' if p.loop > 1 else ''),
                  file=sys.stderr, flush=True)

        # Ctrl-C ends bags.replay with its counts so far (interrupted).
        stats = bags.replay(reader, publish, topics=list(classes), rate=rate,
                            start_s=start_s, loop=loop, should_stop=lambda: not rclpy.ok(),
                            progress=report if progress_interval_s > 0 else None,
                            progress_interval_s=max(progress_interval_s, 1e-3),
                            publish_time=publish_time,
                            time_period_s=1.0 / clock_hz if clock_hz else 0.01)
        if not stats.interrupted and rclpy.ok():
            # A reliable writer must outlive the repairs of its last samples: leaving at once
            # would drop what a subscriber has not acknowledged yet.
            _wait_for_acks(publishers, ACK_TIMEOUT_S)
            _note_unreceived(publishers, unmatched)
        return stats
    finally:
        node.destroy_node()
        if owns_context:
            rclpy.try_shutdown()


def _clock_publisher(node: Node) -> Callable[[int], None]:
    """Return a function that publishes a time (ns) on /clock.

    It publishes best effort with depth 1, like the subscription use_sim_time makes.
    """
    from builtin_interfaces.msg import Time
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    publisher = node.create_publisher(
        Clock, CLOCK_TOPIC, QoSProfile(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT))

    def publish_time(ns: int) -> None:
        sec, nanosec = divmod(ns, 1_000_000_000)
        _unless_shut_down(publisher.publish, Clock(clock=Time(sec=sec, nanosec=nanosec)))
    return publish_time


def _unless_shut_down(call: Callable[..., Any], *args: Any) -> Any:
    """Return call(*args), or None if a signal has just shut rclpy down.

    ``call`` is a publisher's publish or its subscription count; a signal's handler
    invalidates the context between the replay's should_stop() and this call.
    """
    import rclpy

    try:
        return call(*args)
    except Exception:   # rclpy's RCLError: 'publisher's context is invalid'
        if rclpy.ok():
            raise
        return None


def _wait_for_resume(node: Node) -> bool:
    """Serve ~/resume until it is called (True) or rclpy shuts down (False)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from std_srvs.srv import Trigger

    resumed = []

    def resume(_request: Any, response: Any) -> Any:
        resumed.append(True)
        response.success, response.message = True, 'replaying'
        return response

    node.create_service(Trigger, '~/resume', resume)
    name = node.resolve_service_name('~/resume')     # /moirl_replay/resume unless remapped
    print(f'moirl replay: paused; call {name} (std_srvs/srv/Trigger) to start',
          file=sys.stderr, flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not resumed and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        return False
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
    if resumed:
        # Said also for the caller: a response can be lost (the caller's reader not matched
        # yet) when the request was taken.
        print(f'moirl replay: resumed ({name} called)', file=sys.stderr, flush=True)
    return bool(resumed)


def _note_unreceived(publishers: dict[str, Any], unmatched: dict[str, int]) -> None:
    """Name each topic whose messages went out before any subscriber had matched.

    A replay that starts at once beats DDS discovery (up to about a second), and they reached
    no one (a latched topic's history reaches a subscriber that matches before the replay
    ends).
    """
    from rclpy.qos import QoSDurabilityPolicy

    for name, count in unmatched.items():
        publisher = publishers[name]
        latched = publisher.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
        if count and not (latched and publisher.get_subscription_count()):
            print(f'moirl replay: note: {name}: {count} message(s) went out before any '
                  'subscriber had matched and reached no one; start the subscribers first '
                  '(the replay waits --wait-for-subscribers TIMEOUT s for them)',
                  file=sys.stderr)


def _wait_for_acks(publishers: dict[str, Any], timeout_s: float) -> None:
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout_s
    for name, pub in publishers.items():
        left = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            print(f'moirl replay: note: {name}: not every subscriber acknowledged the last '
                  f'messages within {timeout_s:g} s', file=sys.stderr)


def _wait_for_subscribers(publishers: dict[str, Any], timeout_s: float,
                          minimum: int = 1) -> bool:
    """Wait until every publisher has ``minimum`` subscribers or ``timeout_s`` passed.

    Returns:
        False if rclpy shut down meanwhile (Ctrl-C), else True (with a note on a timeout).
    """
    import rclpy

    # Counted by our own publishers: what matters is that *they* matched every subscriber.
    began = time.monotonic()
    deadline = began + timeout_s
    try:
        while time.monotonic() < deadline:
            counts = [_unless_shut_down(p.get_subscription_count) for p in publishers.values()]
            if not rclpy.ok():
                return False
            if all(c >= minimum for c in counts):
                print(f'moirl replay: subscribers matched after {time.monotonic() - began:.2f} '
                      f's ({minimum} or more on every topic)', file=sys.stderr, flush=True)
                return True
            time.sleep(0.02)
    except KeyboardInterrupt:
        return False
    lonely = [n for n, p in publishers.items()
              if (_unless_shut_down(p.get_subscription_count) or 0) < minimum]
    print(f'moirl replay: note: fewer than {minimum} subscriber(s) after {timeout_s:g} s on '
          f'{", ".join(lonely)}; replaying anyway', file=sys.stderr)
    return True


def _open_noting(path: str) -> bags.BagReader:
    """open_bag, printing what was cut from a bag whose writer died (instead of warning)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', bags.BagRecoveredWarning)
        reader = bags.open_bag(path)
    for note in reader.notes:
        print(f'moirl: note: {note}', file=sys.stderr)
    return reader


# ------------------------------------------------------------------------------- record
class BagRecorder:
    """Subscribes raw to topics as they appear in the ROS graph and writes them to a bag.

    Runs on ``node``'s executor (single-threaded: callbacks never race the writer). Types come
    from ``node.get_topic_names_and_types()``; their definitions from the ament index.
    """

    def __init__(self, node: Node, bag: bags.BagWriter, *, topics: Sequence[str] | None = None,
                 checkpoint_interval_s: float = 1.0,
                 note: Callable[[str], None] = lambda text: print(text, file=sys.stderr)) -> None:
        self._node = node
        self._bag = bag
        self._topics = None if topics is None else set(topics)
        self._note = note
        self._subscriptions: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self.count = 0
        self._poll_graph()
        node.create_timer(0.2, self._poll_graph)
        node.create_timer(checkpoint_interval_s, bag.checkpoint)
        if self._topics:
            # A mistyped name would otherwise record nothing without a word until Ctrl-C.
            self._absent_timer = node.create_timer(ABSENT_NOTE_S, self._note_absent)

    @property
    def recording(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subscriptions)

    def _note_absent(self) -> None:
        """Once: name each requested topic no publisher has offered yet, with a near name."""
        import difflib

        self._node.destroy_timer(self._absent_timer)
        # Offered topics only: a requested one with only subscribers so far is in the graph
        # too, and would be suggested for itself.
        offered = [name for name, _ in self._node.get_topic_names_and_types()
                   if self._node.count_publishers(name)]
        for name in sorted(self._topics - set(self._subscriptions) - self._skipped):
            # A typo's distance: /moirl/wieghts for /moirl/weights, not any /moirl/ topic.
            close = difflib.get_close_matches(name, [t for t in offered if t != name], n=1,
                                              cutoff=0.8)
            self._note(f'moirl record: note: no publisher of {name} after {ABSENT_NOTE_S:g} s; '
                       'still waiting for one'
                       + (f' (did you mean {close[0]}?)' if close else ''))

    def _poll_graph(self) -> None:
        for name, types in self._node.get_topic_names_and_types():
            if name in self._subscriptions or name in self._skipped:
                continue
            if self._topics is None and name in NOISE_TOPICS:
                continue
            if self._topics is not None and name not in self._topics:
                continue
            infos = self._node.get_publishers_info_by_topic(name)
            if not infos:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            self._subscribe(name, types, infos)

    def _subscribe(self, name: str, types: list[str], infos: list[Any]) -> None:
        msgtype = types[0]
        if len(types) > 1:
            self._note(f'moirl record: note: {name} has several types ({", ".join(types)}); '
                       f'recording {msgtype}')
        cls = message_class(msgtype)
        if cls is None:
            self._skipped.add(name)
            self._note(f'moirl record: note: skipping {name} ({msgtype}): message type not '
                       'installed here')
            return
        try:
            self._bag.add_topic(name, msgtype, qos=[_to_bag_qos(i.qos_profile) for i in infos])
        except BagError as exc:
            self._skipped.add(name)
            self._note(f'moirl record: note: skipping {name}: {exc}')
            return
        write = self._bag.write

        def on_message(raw: bytes, topic: str = name) -> None:
            write(topic, raw, time.time_ns())
            self.count += 1

        self._subscriptions[name] = self._node.create_subscription(
            cls, name, on_message, _subscription_qos(infos), raw=True)
        self._note(f'moirl record: recording {name} ({msgtype})')


def _subscription_qos(infos: list[Any]) -> QoSProfile:
    """Like rosbag2: latched only if every publisher is, reliable only if every one is."""
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    profiles = [i.qos_profile for i in infos]
    reliable = all(p.reliability == QoSReliabilityPolicy.RELIABLE for p in profiles)
    latched = all(p.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        depth=1000,  # a recorder must not drop a burst
        reliability=(QoSReliabilityPolicy.RELIABLE if reliable
                     else QoSReliabilityPolicy.BEST_EFFORT),
        durability=(QoSDurabilityPolicy.TRANSIENT_LOCAL if latched
                    else QoSDurabilityPolicy.VOLATILE))


def _to_bag_qos(profile: QoSProfile) -> bags.Qos:
    """Return an rclpy QoS profile as stored in rosbag2 metadata (history, depth, policies)."""
    from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSReliabilityPolicy

    qos = bags.qos_profile(
        reliable=profile.reliability != QoSReliabilityPolicy.BEST_EFFORT,
        transient_local=profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL,
        depth=int(profile.depth))
    if profile.history == QoSHistoryPolicy.KEEP_ALL:
        qos = qos._replace(history=bags.QosHistory.KEEP_ALL)
    return qos


def cmd_record(args: argparse.Namespace) -> int:
    """``moirl record OUT [--topics ...] [--storage mcap|sqlite3]``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    topics = None if args.topics is None else [_full_topic_name(t) for t in args.topics]
    bag = bags.BagWriter(args.out, storage=args.storage)
    bag.open()
    try:
        rclpy.init()
        node = rclpy.create_node('moirl_record')
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            BagRecorder(node, bag, topics=topics,
                        checkpoint_interval_s=args.checkpoint_interval)
            print(f'moirl record: writing {args.out} ({args.storage}); Ctrl-C stops',
                  file=sys.stderr, flush=True)
            executor.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            executor.shutdown(timeout_sec=0)
            node.destroy_node()
            rclpy.try_shutdown()
    finally:
        bag.close()  # after the node is gone: no callback can write to a closed bag
    counts = _final_counts(args.out)
    print(f'moirl record: wrote {sum(counts.values())} messages on {len(counts)} topics to '
          f'{args.out}', flush=True)
    return 0


def _full_topic_name(name: str) -> str:
    """Return a --topics name as the graph lists it ('chatter' -> '/chatter').

    Raises:
        BagError: not a valid ROS topic name.
    """
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    from moirl_ros.msg_utils import rcl_error_line

    try:
        full = expand_topic_name(name, 'moirl_record', '/')
        validate_full_topic_name(full)
    except (InvalidTopicNameException, ValueError) as exc:
        raise BagError(f'--topics: {name!r} is not a valid topic name: '
                       f'{rcl_error_line(exc)}') from None
    return full


def _final_counts(path: str) -> dict[str, int]:
    try:
        return {t.name: t.count for t in bags.bag_info(path).topics}
    except BagError:
        return {}
