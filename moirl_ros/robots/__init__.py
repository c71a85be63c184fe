"""Robot models: the project's Kuka iiwa14 (Pinocchio + MuJoCo from one table) and
example-robot-data arms by name."""

from moirl_ros.robots.geometry import add_scene, Box, Capsule, Scene
from moirl_ros.robots.model import known_robots, load_robot, RobotModel

__all__ = ['Box', 'Capsule', 'RobotModel', 'Scene', 'add_scene', 'known_robots', 'load_robot']
