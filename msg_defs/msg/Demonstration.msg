# One demonstrated motion, resampled to the optimal control time step.
std_msgs/Header header

# Unique per recorder run, increasing (e.g. "demo-0003").
string id

# The scene the demonstration was shown in.
Scene scene

# Joint names of the trajectory, in the order of every point's arrays.
string[] joint_names

# Knots 0..T at a constant time step: positions (rad), velocities (rad/s) and
# efforts (Nm, the torques applied on each interval; the last knot repeats the previous one),
# time_from_start of knot k = k * dt.
trajectory_msgs/JointTrajectory trajectory
