# The task a demonstration is shown in and the robot acts in.
# Frame of all poses and positions: header.frame_id (the robot's base frame, "world").
std_msgs/Header header

# Robot description name known to moirl_ros.robots (e.g. "iiwa14", "panda").
string robot_name

# Name of the scene (e.g. "kuka", "kuka_changed"), informative.
string name

# End-effector goal position, m.
geometry_msgs/Point goal

# Obstacles: obstacles[i] is placed at obstacle_poses[i]; both arrays have the same length.
shape_msgs/SolidPrimitive[] obstacles
geometry_msgs/Pose[] obstacle_poses
# Names of the obstacles (they name the cost features, e.g. obstacle_<link>_<name>): empty, or
# one per obstacle.
string[] obstacle_names

# Joint names and start joint positions (rad), same order and length.
string[] joint_names
float64[] start_positions
