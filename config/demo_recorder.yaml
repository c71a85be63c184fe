# demo_recorder parameters (every one, at its default unless noted; see `demo_recorder --help`).
#   demo_recorder --ros-args --params-file config/demo_recorder.yaml
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    # auto: cut each motion out of the stream (the arm is still, moves, is still again);
    # service: record between ~/start and ~/stop (std_srvs/Trigger).
    mode: auto
    joint_states_topic: /joint_states
    # The optimal control time step (s) the learner's problem uses; knots 0..T at k * dt.
    dt: 0.01
    # Robot for joint names and inverse dynamics when the Scene names none.
    robot_name: iiwa14
    # auto mode: a joint faster than this (rad/s) means the arm moves; still for still_time (s)
    # ends the motion. The speed is a linear fit over speed_window (s); the node raises the
    # threshold above the speed the source's measured noise makes.
    velocity_threshold: 0.05
    still_time: 0.25
    speed_window: 0.05
    # Validation of a recording: enough samples, none lost, not endless.
    min_samples: 10
    max_gap: 0.1
    max_duration: 60.0
    # auto: measured efforts when every sample has them, else Pinocchio RNEA; rnea; measured.
    effort_source: auto
    # true for sources that leave header.stamp at zero.
    use_receive_time: false
    # Samples up to this much (s) older than the newest are put back in stamp order.
    reorder_window: 0.01
    # smoothing: positions smoothed as the stream's noise and stamp jitter ask (real drivers,
    # people); interpolate: exact interpolation, for clean streams (docs/recording.md).
    estimator: smoothing
    # auto mode: seconds between the lines that say why no motion is cut.
    status_period: 5.0
    # service mode: a take loses the rest before and after its motion (false: everything
    # between ~/start and ~/stop).
    trim_rest: true
    # Demonstration ids '<id_prefix>-0001', ...; '' = 'demo-<UTC start time>'.
    id_prefix: ''
    # rosbag2 directory (must not exist) for accepted demonstrations; '' = no bag.
    bag_path: ''
    # Stop recording after this many published demonstrations (0 = no limit).
    max_demonstrations: 0
