# Point-mass scene pm1 (paper Section IV-A), the built-in scene of `moirl learn pm1`.
# Format of `moirl learn pm1 --scene FILE`: positions in m, times in s.
# obstacles: discs with centre, radius and activation margin (the obstacle feature is
# zero beyond radius + margin). expert_weights are hidden from the learner; an
# 'obstacle' entry sets every obstacle_i of its phase. rollout_box (xmin, xmax,
# ymin, ymax) is where the generalisation check draws its starts.
name: pm1
start: [0.0, 5.0]
goal: [10.0, 5.0]
duration: 1.5
dt: 0.05
mass: 1.0
rollout_box: [-1.0, 2.0, 1.0, 9.0]
obstacles:
- centre: [5.0, 4.8]
  radius: 1.0
  margin: 0.5
expert_weights:
  running: {goal: 0.05, xreg: 0.01, ureg: 0.02, obstacle: 40.0}
  terminal: {goal: 50.0, xreg: 0.01, obstacle: 40.0}
