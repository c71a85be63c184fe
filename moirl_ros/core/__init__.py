"""ROS-free core: features, optimal control problems, MO-IRL and its baselines.

Nothing below this package imports rclpy.
"""
