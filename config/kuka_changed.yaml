# Kuka iiwa14 scene 'kuka_changed' (paper Section IV-B, changed environment): the obstacles
# form a slot in a wall (sill, lintel, post) with a box behind it and the goal moved, so the
# wrist must thread through the slot. Same format as config/kuka.yaml.
name: kuka_changed
robot: iiwa14
start: [-0.66, 0.41, 0.0, 1.97, 0.0, -0.78, 0.0]
goal: [0.5, 0.3, 0.5]
margin: 0.05
horizon: 100
dt: 0.01
boxes:
- name: sill
  position: [0.55, 0.0, 0.175]
  size: [0.6, 0.06, 0.35]
- name: lintel
  position: [0.6, 0.0, 0.8]
  size: [0.5, 0.06, 0.2]
- name: post
  position: [0.85, 0.0, 0.5]
  size: [0.1, 0.06, 0.7]
- name: back
  position: [0.75, 0.45, 0.5]
  size: [0.1, 0.2, 0.4]
expert_weights:
  running: {goal: 0.01, xreg: 0.001, ureg: 0.0001, obstacle: 1.0}
  terminal: {goal: 1.0, xreg: 0.001, obstacle: 1.0}
