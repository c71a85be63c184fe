# Parameters of hand_guide (moirl_ros/nodes/hand_guide.py):
#   hand_guide --ros-args --params-file config/hand_guide.yaml
# Every parameter is read once at start (read-only). Numbers may be written as ints.
# Why these gains: docs/design/hand_guide.md.
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    robot_name: iiwa14         # robot model (moirl_ros.robots.load_robot)
    enabled: false             # true: guide from the start; else wait for ~/enable (SetBool)
    joint_states_topic: /joint_states            # sensor_msgs/JointState
    handle_topic: /moirl/handle                  # geometry_msgs/PoseStamped, scene frame
    command_topic: /effort_controller/commands   # std_msgs/Float64MultiArray torques
    end_effector_rate: 30.0    # most ~/end_effector messages per s (0 = one per JointState)
    stiffness: 2000.0          # N/m, spring from the end effector to the handle
    damping_ratio: 1.0         # of the spring and the box repulsion (1 = critical)
    max_force: 100.0           # N, largest spring force
    max_frequency: 5.0         # Hz, no faster spring (or box repulsion) mode than this
    max_speed: 0.5             # m/s, the end effector's speed toward a handle far away
    joint_damping: 2.0         # 1/s, torque -c M(q) qdot
    orientation_frequency: 3.0 # Hz, to the handle's orientation (0: the wrist free)
    posture_frequency: 0.5     # Hz, null-space posture about the configuration at enable
    speed_fraction: 0.5        # a joint above this fraction of its velocity limit is braked
    speed_damping: 15.0        # 1/s, the brake's rate on the excess speed
    limit_margin: 0.1          # rad, joint-limit repulsion starts this far from a limit
    limit_frequency: 6.0       # Hz, joint-limit repulsion (critically damped)
    box_margin: 0.05           # m, box repulsion starts this far from a box
    box_stiffness: 5000.0      # N/m, box repulsion
