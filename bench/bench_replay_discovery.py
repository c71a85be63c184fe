#!/usr/bin/env python3
"""Benchmark `moirl replay` into a subscriber that is already running: how many arrive.

Workload: a bag of 500 sensor_msgs/JointState (250 Hz, 2 s; reliable, volatile). Per try a
subscriber process (test/support/count_messages.py: reliable, volatile, depth 1000) starts
and says it is ready; then `moirl replay BAG --rate R` runs to its end in its own process, and
the messages the subscriber received are counted. Each mode runs ``--tries`` times:
  default  `moirl replay` as a user types it (its default --wait-for-subscribers);
  no-wait  `--wait-for-subscribers 0`: the replay publishes at once, before discovery has
           matched the subscriber.
Printed per try: messages received, the replay's wall time, and when its publisher matched
the subscriber (the replay's own line, where it prints one).

Usage: python bench/bench_replay_discovery.py [--tries 5] [--messages 500] [--rate 10]
                                              [--modes default no-wait]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from bench_bags import joint_states
from moirl_ros import bags
from moirl_ros.ros_domain import use_local_domain

ROOT = Path(__file__).resolve().parents[1]
SUBSCRIBER = ROOT / 'test' / 'support' / 'count_messages.py'
TOPIC = '/bench/joint_states'
MODES = {'default': [], 'no-wait': ['--wait-for-subscribers', '0']}
#: After the replay has ended: how long the count may stay still before it is final (s).
SETTLE_S = 2.0


class Subscriber:
    """The subscriber process; a thread reads its lines (``ready``, ``received N``)."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen([sys.executable, str(SUBSCRIBER), TOPIC],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True)
        self.ready = threading.Event()
        self.count = 0
        self.last_change = time.monotonic()
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            if line.startswith('ready'):
                self.ready.set()
            elif line.startswith('received '):
                self.count = int(line.split()[1])
                self.last_change = time.monotonic()

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.thread.join(timeout=5)


def one_try(bag: Path, mode: str, rate: float, expected: int) -> dict:
    subscriber = Subscriber()
    try:
        if not subscriber.ready.wait(timeout=60):
            raise RuntimeError('the subscriber did not start:\n' + ''.join(subscriber.lines))
        began = time.monotonic()
        replay = subprocess.run(
            [sys.executable, '-m', 'moirl_ros.cli', 'replay', str(bag), '--rate', str(rate),
             '--progress', '0', *MODES[mode]],
            capture_output=True, text=True, timeout=120, check=False)
        wall = time.monotonic() - began
        if replay.returncode != 0:
            raise RuntimeError(f'moirl replay failed ({replay.returncode}):\n{replay.stderr}')
        while (subscriber.count < expected
               and time.monotonic() - max(subscriber.last_change, began + wall) < SETTLE_S):
            time.sleep(0.05)
    finally:
        subscriber.stop()
    matched = re.search(r'matched after ([\d.]+) s', replay.stderr)
    return {'received': subscriber.count, 'wall_s': wall,
            'matched_s': float(matched.group(1)) if matched else None,
            'note': 'reached no one' in replay.stderr}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--tries', type=int, default=5)
    parser.add_argument('--messages', type=int, default=500)
    parser.add_argument('--rate', type=float, default=10.0,
                        help='replay speed factor (default 10: the 2 s bag in 0.2 s)')
    parser.add_argument('--modes', nargs='+', choices=list(MODES), default=list(MODES))
    args = parser.parse_args()
    domain = use_local_domain()
    print(f'ROS_DOMAIN_ID={domain}; {args.messages} JointState at 250 Hz, --rate {args.rate:g}',
          flush=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        with bags.BagWriter(bag, storage='mcap') as writer:
            writer.add_topic(TOPIC, bags.JOINT_STATE_TYPE, qos=[bags.JOINT_STATE_QOS])
            for stamp, raw in joint_states(args.messages, 1_700_000_000_000_000_000):
                writer.write(TOPIC, raw, stamp)
        for mode in args.modes:
            for i in range(args.tries):
                row = {'mode': mode, 'try': i + 1, **one_try(bag, mode, args.rate,
                                                             args.messages)}
                rows.append(row)
                print(f"  {mode} {i + 1}: {row['received']}/{args.messages}", flush=True)
    print(f'\n| mode | try | received / {args.messages} | replay wall (s) | matched after (s) '
          '| "reached no one" note |')
    print('|---|---|---|---|---|---|')
    for r in rows:
        matched = '-' if r['matched_s'] is None else f"{r['matched_s']:.2f}"
        print(f"| {r['mode']} | {r['try']} | {r['received']} | {r['wall_s']:.2f} | {matched} "
              f"| {'yes' if r['note'] else 'no'} |")
    for mode in args.modes:
        got = [r['received'] for r in rows if r['mode'] == mode]
        full = sum(g == args.messages for g in got)
        print(f'{mode}: all {args.messages} delivered in {full}/{len(got)} tries; received '
              f'{min(got)}-{max(got)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
