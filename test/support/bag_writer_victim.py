"""A demo recorder stand-in for the kill -9 test: N demonstrations, then one it never finishes.

Usage: python test/support/bag_writer_victim.py BAG STORAGE N

Appends N complete demonstrations to a DemonstrationBag (each durable on return), prints
``COMMITTED N``, then streams the joint states of demonstration N+1 forever (checkpointing now
and then, as a recorder streaming to disk would), printing ``STREAMING`` once it has written
some: the test kills it with SIGKILL somewhere in that stream.
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bag_messages as m  # noqa: E402
from moirl_ros.bags import DemonstrationBag  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

STREAM = 120  # joint states per complete demonstration


def main() -> None:
    path, storage, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    bag = DemonstrationBag(path, storage=storage).open()
    for k in range(n):
        bag.append(m.joint_stream(k, STREAM), serialize_message(m.demonstration(k)),
                   serialize_message(m.scene(k)), timestamp_ns=m.demo_time(k, STREAM))
    print(f'COMMITTED {n}', flush=True)
    j = 0
    while True:  # never closes: only SIGKILL ends this
        bag.write_joint_state(serialize_message(m.joint_state(n, j)), m.joint_state_time(n, j))
        j += 1
        if j % 50 == 0:
            bag.checkpoint()
        if j == 200:
            print('STREAMING', flush=True)


if __name__ == '__main__':
    main()
