# Parameters of irl_node (moirl_ros/nodes/irl_node.py), every one at its default:
#   irl_node --ros-args --params-file config/irl_node.yaml
# Every parameter is read once at start (read-only). Numbers may be written as ints.
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    task: kuka                 # features and MO-IRL preset (an arm task: kuka, kuka_changed)
    # Directory for the weights and demonstrations, reloaded at start ('' keeps nothing).
    state_dir: ''
    seed: 0
    oc_max_iter: 100           # SQP iteration cap of each OC solve
    oc_tol: 1.0e-04            # SQP tolerance of each OC solve, per unit of max(w)
    demonstration_topic: /moirl/demonstration
    min_knots: 10              # a shorter demonstration is rejected
    max_knots: 10000           # a longer one is rejected too (~0.34 MB a knot, Kuka)
    # Learn from each demonstration on arrival; false keeps it (checked, saved) until ~/learn.
    auto_learn: true
    max_versions: 200          # weight versions kept for ~/undo (memory, state_dir, topic)
    # MO-IRL options (moirl_ros.core.irl.moirl.MoIrlOptions), here the Kuka preset; a value
    # <= 0 or '' unsets an optional one (upper_bound 0.0: no upper bound).
    moirl:
      w0: 0.01
      max_iter: 30
      n_subsets: 1
      l1: 0.0
      l2: 0.0
      window: 1
      shrink_floor: 0.75
      max_growth: 4.0
      upper_bound: 0.0
      sign_flip_damping: true
      step_acceptance: true
      c1: 0.0001
      c2: 0.9
      alpha_factor: 0.25
      max_trials: 4
      skip_m1_if_ascent: true
      m2_initial: 'inf'           # quoted: ROS would read inf as a number
      normalize_merits: true
      feature_tol: 0.01
      weight_tol: 0.001
      cost_gap_tol: 0.01
      cost_gap_one_sided: true
      # Stall test: stop at the best attainable match of a take that is no optimum, when
      # neither the feature distance nor the cost gap fell by stall_tol in stall_window
      # iterations (docs/learning_stop.md; stall_window 0: off, as in the paper).
      stall_window: 4
      stall_tol: 0.15
      lbfgs_max_iter: 200
      lbfgs_gtol: 1.0e-08
      w0_jitter: 0.0
      unidentified_prior: family_max
      relative_m1: false   # true after a restart from saved weights (docs/algorithm.md)
