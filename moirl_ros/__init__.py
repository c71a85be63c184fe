"""moirl_ros: online cost learning with MO-IRL on ROS 2."""

__version__ = '0.1.0'
