"""Subscribe to topics and write every received message as one JSON line (field for field).

Usage: python test/support/echo_messages.py OUT.jsonl TOPIC=pkg/msg/Type [...]
"""

import importlib
import json
import sys

from moirl_ros.msg_utils import message_to_dict
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile


def load_type(name: str):
    package, _, type_name = name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), type_name)


class Echo(Node):

    def __init__(self, out_path: str, specs: list[str]) -> None:
        super().__init__('echo_messages')
        self._out = open(out_path, 'a')
        qos = QoSProfile(depth=10, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
        for spec in specs:
            topic, type_name = spec.split('=')
            self.create_subscription(load_type(type_name), topic,
                                     lambda msg, t=topic: self._write(t, msg), qos)

    def _write(self, topic: str, msg) -> None:
        self._out.write(json.dumps({'topic': topic, 'message': message_to_dict(msg)}) + '\n')
        self._out.flush()


def main() -> None:
    rclpy.init()
    node = Echo(sys.argv[1], sys.argv[2:])
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
