"""Robot models: the project's Kuka iiwa14 (Pinocchio + MuJoCo from one table) and
example-robot-data arms by name."""

from moirl_ros.robots.geometry import Box, Capsule, Scene, add_scene
from moirl_ros.robots.model import RobotModel, known_robots, load_robot

__all__ = ['Box', 'Capsule', 'RobotModel', 'Scene', 'add_scene', 'known_robots', 'load_robot']
