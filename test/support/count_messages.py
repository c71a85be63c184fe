"""Subscribe to one JointState topic and print one line per message received.

Usage: python test/support/count_messages.py TOPIC

Reliable and volatile (as a node subscribes to joint states), deep enough that no burst is
dropped. Prints ``ready`` once the subscription exists (the process is then a running
subscriber that a replay started after it has to discover) and ``received N`` per message.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from sensor_msgs.msg import JointState


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('count_messages')
    count = 0

    def on_message(_msg: JointState) -> None:
        nonlocal count
        count += 1
        print(f'received {count}', flush=True)

    node.create_subscription(
        JointState, sys.argv[1], on_message,
        QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE,
                   durability=QoSDurabilityPolicy.VOLATILE))
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
