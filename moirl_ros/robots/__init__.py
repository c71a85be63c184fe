"""Robot models: the project's Kuka iiwa14 and example-robot-data arms by name.

The Kuka iiwa14 is Pinocchio + MuJoCo from one table.
"""

from moirl_ros.robots.geometry import add_scene, Box, Capsule, Scene
from moirl_ros.robots.model import known_robots, load_robot, RobotModel

__all__ = ['Box', 'Capsule', 'RobotModel', 'Scene', 'add_scene', 'known_robots', 'load_robot']
