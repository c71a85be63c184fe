# Point-mass scene pm2 (paper Section IV-A), the built-in scene of `moirl learn pm2`.
# Format of `moirl learn pm2 --scene FILE`: positions in m, times in s.
# obstacles: discs with centre, radius and activation margin (the obstacle feature is
# zero beyond radius + margin). expert_weights are hidden from the learner; an
# 'obstacle' entry sets every obstacle_i of its phase. rollout_box (xmin, xmax,
# ymin, ymax) is where the generalisation check draws its starts.
name: pm2
start: [0.0, 5.0]
goal: [10.0, 5.0]
duration: 2.5
dt: 0.05
mass: 1.0
rollout_box: [-1.0, 2.0, 1.0, 9.0]
obstacles:
- centre: [2.5, 4.4]
  radius: 1.0
  margin: 0.5
- centre: [5.0, 6.6]
  radius: 1.0
  margin: 0.5
- centre: [5.0, 3.1]
  radius: 1.0
  margin: 0.5
- centre: [7.5, 5.4]
  radius: 1.0
  margin: 0.5
expert_weights:
  running: {goal: 0.05, xreg: 0.01, ureg: 0.02, obstacle: 40.0}
  terminal: {goal: 50.0, xreg: 0.01, obstacle: 40.0}
