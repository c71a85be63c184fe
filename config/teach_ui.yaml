# Parameters of teach_ui (moirl_ros/nodes/teach_ui.py), every one at its default:
#   teach_ui --ros-args --params-file config/teach_ui.yaml
# Every parameter is read once at start (read-only). Numbers may be written as ints.
/**:                # any node name: applies under -r __node:=... too
  ros__parameters:
    # The page: loopback only unless you open it (docs/teaching.md#exposure).
    host: 127.0.0.1
    port: 8080                 # 0: any free port (logged)
    page_rate: 30.0            # frames per second the page is drawn at
    markers_rate: 5.0          # /moirl/markers at most this often, when something changed (Hz)
    robot_name: iiwa14
    joint_states_topic: /joint_states
    handle_topic: /moirl/handle
    # The nodes whose services the teaching cycle calls.
    recorder: /demo_recorder   # ~/start, ~/stop (mode: service)
    learner: /irl_node         # ~/learn, ~/undo
    sim: /sim_node             # ~/reset, ~/scene
    mpc: /mpc_node             # ~/enable, ~/active_weights
    guide: /hand_guide         # ~/enable
