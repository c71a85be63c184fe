# Parameters of sim_node (sim_bridge/sim_node.py):
#   sim_node --ros-args --params-file config/sim_node.yaml
# Every parameter is read once at start (read-only). Numbers may be written as ints.
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    # Scene YAML (goal, boxes with pose and size, start configuration; layout in
    # sim_bridge/scene.py; task keys such as expert_weights are ignored). A relative path is
    # looked up in the cwd, then in share/moirl_ros/ (the default: the Kuka task). ''
    # simulates the robot alone at home.
    scene_file: config/kuka.yaml
    # Start joint positions (rad, robot joint order); remove to use the scene's start.
    # start_configuration: [0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0]
    timestep: 0.001            # physics step, s (1 kHz)
    publish_rate: 250.0        # /joint_states, Hz (wall clock)
    real_time_factor: 1.0      # simulated s per wall s
    command_timeout: 0.2       # wall s without a good command -> gravity-compensated hold
    hold_frequency: 5.0        # Hz, natural frequency of the critically damped hold
    lockstep: false            # true: physics advances lockstep_period per command only
    lockstep_period: 0.01      # s, a whole number of timesteps
    publish_clock: false       # also publish /clock (simulated time)
