# Point-mass scene pm3 (paper Section IV-A), the built-in scene of `moirl learn pm3`.
# Format of `moirl learn pm3 --scene FILE`: positions in m, times in s.
# obstacles: discs with centre, radius and activation margin (the obstacle feature is
# zero beyond radius + margin). expert_weights are hidden from the learner; an
# 'obstacle' entry sets every obstacle_i of its phase. rollout_box (xmin, xmax,
# ymin, ymax) is where the generalisation check draws its starts.
name: pm3
start: [0.0, 5.0]
goal: [10.0, 5.0]
duration: 2.5
dt: 0.05
mass: 1.0
rollout_box: [-1.0, 2.0, 1.0, 9.0]
obstacles:
- centre: [2.6, 5.3]
  radius: 0.9
  margin: 0.5
- centre: [4.6, 7.3]
  radius: 0.9
  margin: 0.5
- centre: [5.1, 3.6]
  radius: 0.9
  margin: 0.5
- centre: [7.4, 5.9]
  radius: 0.9
  margin: 0.5
- centre: [7.8, 2.6]
  radius: 0.9
  margin: 0.5
expert_weights:
  running: {goal: 0.05, xreg: 0.01, ureg: 0.02, obstacle: 40.0}
  terminal: {goal: 50.0, xreg: 0.01, obstacle: 40.0}
