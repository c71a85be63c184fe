"""The QoS of the project's topics: one profile per kind of topic, for both of its ends.

State a late joiner needs is reliable and transient_local; how much of it it needs is the
depth. Streams (joint states, commands, plans) stay with each node: their depths are about
that node's timing.
"""

from __future__ import annotations

from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy

#: State of which only the latest value matters: the scene, the weights (and, for
#: mpc_node, the latest demonstration).
LATCHED = QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: Demonstrations are few and each one matters: an irl_node (or a bag recorder) started after
#: the expert demonstrated still receives every demonstration published so far, up to 100.
DEMONSTRATION_QOS = QoSProfile(depth=100, history=QoSHistoryPolicy.KEEP_LAST,
                               reliability=QoSReliabilityPolicy.RELIABLE,
                               durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
#: The learning curve so far: a late joiner (a plot, a monitor, a subscriber whose match the
#: node had not seen yet when a 0.1 s run began) still gets every iteration, up to 100.
STATUS_QOS = QoSProfile(depth=100, history=QoSHistoryPolicy.KEEP_LAST,
                        reliability=QoSReliabilityPolicy.RELIABLE,
                        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)
