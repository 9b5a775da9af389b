# Seconds, for tests: a small random lake, two short-budget agents, a couple of episodes.
env:
  map: "random:7:24x24"
  n_agents: 2
  batch: 2
  max_distance: 40.0
  start_separation: 3.0
simulate:
  episodes: 3
  epsilon: 0.3
run:
  name: smoke
