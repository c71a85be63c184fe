# Kuka iiwa14 reach scene 'kuka' (paper Section IV-B), the built-in scene of `moirl learn kuka`.
# Format of `moirl learn kuka --scene FILE` and of the simulator's scene files
# (sim_bridge/scene.py reads the geometry and ignores the task keys margin, horizon, dt,
# expert_weights). Positions in m, angles in rad, times in s.
# start: joint configuration (iiwa_joint_1..7), at rest. goal: end-effector (iiwa_link_ee)
# position. boxes: centre position, size = full edge lengths (or half_extents), optional
# quaternion [w, x, y, z] or rpy. margin: the obstacle features are zero when a capsule is
# farther than this from a box. expert_weights are hidden from the learner; an 'obstacle'
# entry sets every (capsule, box) pair of its phase (names obstacle_<link>_<box>).
name: kuka
robot: iiwa14
start: [-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0]
goal: [0.45, 0.35, 0.45]
margin: 0.05
horizon: 100
dt: 0.01
boxes:
- name: pillar
  position: [0.55, 0.0, 0.25]
  size: [0.12, 0.12, 0.5]
- name: beam
  position: [0.45, 0.0, 0.85]
  size: [0.3, 0.4, 0.06]
- name: block
  position: [0.75, 0.25, 0.35]
  size: [0.15, 0.15, 0.3]
- name: shelf
  position: [0.45, 0.4, 0.25]
  size: [0.2, 0.2, 0.1]
expert_weights:
  running: {goal: 0.01, xreg: 0.001, ureg: 0.0001, obstacle: 1.0}
  terminal: {goal: 1.0, xreg: 0.001, obstacle: 1.0}
