# Parameters of mpc_node (moirl_ros/nodes/mpc_node.py), every one at its default:
#   mpc_node --ros-args --params-file config/mpc_node.yaml
# Every parameter is read once at start (read-only). Numbers may be written as ints.
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    task: kuka                 # features of the cost; the scene itself comes on /moirl/scene
    # The plan: `knots` knots over the time left until the task's end (0: the weights' own
    # CostWeights.duration_s, i.e. the demonstration's length), down to min_horizon_s; then
    # it recedes with hold_horizon_s to hold the goal (see README, "Why the MPC plans ...").
    knots: 20
    duration_s: 0.0
    min_horizon_s: 0.2
    hold_horizon_s: 0.5
    # After the task time also pay the terminal terms as a rate (w_T / hold_horizon_s).
    hold_terminal_cost: true
    rate_hz: 100.0             # one plan per tick; a torque command per tick and per joint state
    max_tick_gap_s: 0.1        # the task clock's largest step per tick: a stall waits (0 = off)
    # After such a gap (in the joint states, or in this node's ticks), a joint this far (rad)
    # from the plan, or the arm at rest at the task's start, restarts the task (0 = never).
    restart_after_jump_rad: 0.2
    sqp_iterations: 1          # per plan (1 = real-time iteration, warm-started)
    # YAML {feature name: weight}; '' waits for /moirl/weights.
    weights_file: ''
    listen_weights: true       # false for the expert teacher, which keeps its file's weights
    # Start the first plan of a task from the latest demonstration of the same scene.
    guide_with_demonstration: true
    demonstration_topic: /moirl/demonstration
    joint_states_topic: /joint_states
    command_topic: /effort_controller/commands
    # Command the arm from the start; false waits for ~/enable (std_srvs/SetBool).
    enabled: true
