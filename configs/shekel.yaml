# The Shekel water-quality-parameter (WQP) benchmark on the patrolled part of Lake Ypacarai,
# paper §5.1 and Table 1: 4 agents, 2-cell (160 m) moves, 400-cell (32 km) budget, tau = 0.01.
env:
  map: ypacarai_south
  benchmark: shekel
  dynamic: false
  n_agents: 4
  movement_length: 2
  max_distance: 400.0
  tau: 0.01
benchmark:
  max_peaks: 6
run:
  name: shekel
