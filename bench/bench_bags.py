#!/usr/bin/env python3
"""Benchmark rosbag2 writing, reading and replay (moirl_ros.bags, moirl replay).

Workload: 10 minutes of 250 Hz sensor_msgs/JointState of a 7-joint arm (150 000 messages).
Per storage (mcap, sqlite3), min/median over repeats of:
  write            BagWriter.write of the raw CDR messages, then close;
  write+checkpoint the same with a checkpoint per second of bag time (as `moirl record` does);
  read raw         iterate open_bag(...) (raw bytes, what a replay needs);
  read+decode      the same, deserialising every message (what learning from a bag needs).
Then `moirl replay --rate 10` of the last 60 s of the bag (2500 msg/s) in a subprocess: once
with nobody subscribed (does the sender keep its schedule?), once received here over DDS by a
reliable rclpy subscriber: messages sent and received vs expected, median spacing and total
span vs recorded / rate (a Python subscriber on a busy machine may be what cannot keep up:
reliable QoS then slows the sender rather than dropping).
Target: write and read each < 5 s; the replay keeps up without dropping messages.

Usage: python bench/bench_bags.py [--repeats 3] [--minutes 10] [--replay-seconds 60]
                                  [--storages mcap sqlite3] [--no-replay]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

from moirl_ros import bags
from moirl_ros.ros_domain import use_local_domain
import numpy as np

RATE_HZ = 250
JOINTS = [f'iiwa_joint_{i}' for i in range(1, 8)]
TOPIC = '/joint_states'


def joint_states(n: int, start_ns: int) -> list[tuple[int, bytes]]:
    """Return n raw JointState messages at 250 Hz, each with its own values."""
    store = bags.make_typestore()
    types = store.types
    header, stamp = types['std_msgs/msg/Header'], types['builtin_interfaces/msg/Time']
    joint_state = types['sensor_msgs/msg/JointState']
    rng = np.random.default_rng(0)
    values = rng.standard_normal((n, 3, 7))
    period = 1_000_000_000 // RATE_HZ
    out = []
    for i in range(n):
        t = start_ns + i * period
        msg = joint_state(header(stamp(t // 1_000_000_000, t % 1_000_000_000), 'world'), JOINTS,
                          values[i, 0], values[i, 1], values[i, 2])
        out.append((t, bytes(store.serialize_cdr(msg, bags.JOINT_STATE_TYPE))))
    return out


def write_bag(path: Path, messages, storage: str, *,
              checkpoint_every_ns: int = 0) -> tuple[float, list[float]]:
    """Seconds to write and close the bag, and the seconds of each checkpoint in it."""
    checkpoints = []
    began = time.perf_counter()
    with bags.BagWriter(path, storage=storage) as bag:
        bag.add_topic(TOPIC, bags.JOINT_STATE_TYPE, qos=[bags.JOINT_STATE_QOS])
        next_checkpoint = messages[0][0] + checkpoint_every_ns
        for stamp, raw in messages:
            bag.write(TOPIC, raw, stamp)
            if checkpoint_every_ns and stamp >= next_checkpoint:
                t = time.perf_counter()
                bag.checkpoint()
                checkpoints.append(time.perf_counter() - t)
                next_checkpoint += checkpoint_every_ns
    return time.perf_counter() - began, checkpoints


def read_bag(path: Path, *, decode: bool) -> tuple[float, int]:
    began = time.perf_counter()
    n = 0
    with bags.open_bag(path) as reader:
        if decode:
            for msg in reader.messages():
                n += len(msg.message.position)  # touch a field: the decode is not lazy-skipped
        else:
            for msg in reader.messages():
                n += len(msg.raw)
    return time.perf_counter() - began, n


def figures(samples: list[float]) -> str:
    return f'min {min(samples):6.3f} s  median {statistics.median(samples):6.3f} s'


def bench_io(messages, storages: list[str], repeats: int, root: Path) -> Path:
    print(f'{len(messages)} JointState messages ({len(JOINTS)} joints, {RATE_HZ} Hz, '
          f'{len(messages) / RATE_HZ / 60:.1f} min), {repeats} repeats')
    keep = None
    for storage in storages:
        timings: dict[str, list[float]] = {k: [] for k in
                                           ('write', 'read raw', 'read+decode')}
        checkpoints: list[float] = []
        for k in range(repeats):
            path = root / f'{storage}_{k}'
            timings['write'].append(write_bag(path, messages, storage)[0])
            if k == 0:  # the recorder's checkpoints: per-checkpoint cost, once is enough
                checkpoints = write_bag(root / f'{storage}_ckpt', messages, storage,
                                        checkpoint_every_ns=1_000_000_000)[1]
                shutil.rmtree(root / f'{storage}_ckpt')
            timings['read raw'].append(read_bag(path, decode=False)[0])
            timings['read+decode'].append(read_bag(path, decode=True)[0])
            if storage == 'mcap' and keep is None:
                keep = path
            elif path != keep:
                shutil.rmtree(path)
        size = sum(f.stat().st_size for f in (keep or path).iterdir()) if keep else 0
        for name, samples in timings.items():
            flag = '' if name == 'read+decode' or min(samples) < 5.0 else '  > 5 s!'
            print(f'  {storage:<7} {name:<12} {figures(samples)}{flag}')
        if checkpoints:
            print(f'  {storage:<7} checkpoint   {len(checkpoints)} (one per bag second): '
                  f'median {statistics.median(checkpoints) * 1e3:.1f} ms, max '
                  f'{max(checkpoints) * 1e3:.1f} ms each (fsync)')
        if storage == 'mcap' and size:
            print(f'  {storage:<7} bag size {size / 1e6:.1f} MB')
    return keep


REPLAY_STATS = re.compile(r'sent (\d+)/(\d+) messages in ([\d.]+) s.*?median ([\d.]+) ms, '
                          r'p99 ([\d.]+) ms, max ([\d.]+) ms')


def bench_replay_alone(path: Path, replay_seconds: float, rate: float) -> bool:
    """Check that the sender itself keeps the schedule: the replay with nobody subscribed.

    False if the replay printed no statistics (it failed).
    """
    with bags.open_bag(path) as reader:
        start = max(0.0, reader.duration_s - replay_seconds)
    argv = [sys.executable, '-m', 'moirl_ros.cli', 'replay', str(path), '--rate',
            str(rate), '--start', f'{start:.6f}', '--progress', '0']
    output = subprocess.run(argv, capture_output=True, text=True, check=False).stdout
    match = REPLAY_STATS.search(output)
    print(f'replay of the last {replay_seconds:g} s at rate {rate:g}, no subscriber (the sender '
          'alone):')
    if not match:
        print('  FAILED, replay output:\n' + output)
        return False
    sent, expected, wall = int(match.group(1)), int(match.group(2)), float(match.group(3))
    want = replay_seconds / rate
    print(f'  sent {sent}/{expected} in {wall:.3f} s vs {want:.3f} s scheduled '
          f'({100 * (wall / want - 1):+.2f} %); send lateness median {match.group(4)} ms, '
          f'p99 {match.group(5)} ms, max {match.group(6)} ms')
    return True


def bench_replay(path: Path, replay_seconds: float, rate: float) -> bool:
    """Run moirl replay in a subprocess, received here: nothing dropped, timing kept.

    False if the replay failed or a message was dropped.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    with bags.open_bag(path) as reader:
        duration = reader.duration_s
        expected = sum(1 for _ in reader.messages(
            start_ns=reader.start_ns + round((duration - replay_seconds) * 1e9)))
    start = max(0.0, duration - replay_seconds)
    arrivals: list[float] = []
    rclpy.init()
    node = rclpy.create_node('bench_bags_receiver')
    sub = node.create_subscription(
        JointState, TOPIC, lambda raw: arrivals.append(time.monotonic()),
        QoSProfile(depth=20000, reliability=QoSReliabilityPolicy.RELIABLE), raw=True)
    resume = node.create_client(Trigger, '/moirl_replay/resume')
    executor = SingleThreadedExecutor()  # one executor: rclpy.spin_once would build one a call
    executor.add_node(node)
    argv = [sys.executable, '-m', 'moirl_ros.cli', 'replay', str(path), '--rate',
            str(rate), '--start', f'{start:.6f}', '--wait-for-subscribers', '20',
            '--start-paused', '--progress', '0']
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # Start it once both ends have matched (see test_bag_replay.py).
        while proc.poll() is None and not (resume.service_is_ready()
                                           and sub.get_publisher_count() > 0):
            executor.spin_once(timeout_sec=0.05)
        executor.spin_until_future_complete(resume.call_async(Trigger.Request()), timeout_sec=20)
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        idle_until = time.monotonic() + 1.0  # drain what is still in flight
        while time.monotonic() < idle_until and len(arrivals) < expected:
            executor.spin_once(timeout_sec=0.05)
    finally:
        output = proc.communicate()[0]
        executor.shutdown(timeout_sec=0)
        node.destroy_node()
        rclpy.shutdown()
    match = re.search(r'sent (\d+)/(\d+) messages.*?p99 ([\d.]+) ms, max ([\d.]+) ms', output)
    sent = int(match.group(1)) if match else -1
    spacing = np.diff(arrivals) if len(arrivals) > 1 else np.zeros(1)
    recorded = 1.0 / RATE_HZ / rate
    span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else 0.0
    want_span = (expected - 1) * recorded
    print(f'replay of the last {replay_seconds:g} s at rate {rate:g} ({expected} messages, '
          f'{expected / (replay_seconds / rate):.0f} msg/s) over DDS to a reliable rclpy '
          'subscriber in this process:')
    print(f'  sent {sent}/{expected}, received {len(arrivals)}/{expected}'
          + ('' if len(arrivals) == expected == sent else '  DROPPED!'))
    print(f'  median spacing {np.median(spacing) * 1e3:.4f} ms vs {recorded * 1e3:.4f} ms '
          f'({100 * (np.median(spacing) / recorded - 1):+.2f} %); span {span:.3f} s vs '
          f'{want_span:.3f} s ({100 * (span / want_span - 1) if want_span else 0:+.2f} %)')
    if match:
        print(f'  send lateness p99 {match.group(3)} ms, max {match.group(4)} ms')
    else:
        print('  FAILED, replay output:\n' + output)
    return bool(match) and len(arrivals) == expected == sent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--replay-seconds', type=float, default=60.0)
    parser.add_argument('--rate', type=float, default=10.0)
    parser.add_argument('--storages', nargs='+', default=list(bags.STORAGES),
                        choices=bags.STORAGES)
    parser.add_argument('--no-replay', action='store_true')
    args = parser.parse_args()
    use_local_domain()
    n = round(args.minutes * 60 * RATE_HZ)
    began = time.perf_counter()
    messages = joint_states(n, 1_700_000_000_000_000_000)
    print(f'(serialising the workload took {time.perf_counter() - began:.1f} s)')
    ok = True
    with tempfile.TemporaryDirectory(prefix='bench-bags-') as tmp:
        kept = bench_io(messages, args.storages, args.repeats, Path(tmp))
        if not args.no_replay:
            if kept is None:
                kept = Path(tmp) / 'replay'
                write_bag(kept, messages, 'mcap')
            ok = bench_replay_alone(kept, args.replay_seconds, args.rate)
            ok = bench_replay(kept, args.replay_seconds, args.rate) and ok
    return 0 if ok else 1  # make bench stops on a replay that failed


if __name__ == '__main__':
    sys.exit(main())
