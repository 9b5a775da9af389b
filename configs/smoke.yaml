# Seconds, for tests: a small random lake, two short-budget agents, a couple of episodes.
env:
  map: "random:7:32x32"
  n_agents: 2
  batch: 2
  max_distance: 40.0
  start_separation: 3.0
simulate:
  episodes: 3
  epsilon: 0.3
run:
  name: smoke
replay:
  capacity: 5000
  min_size: 64
learner:
  batch_size: 32
  threads: 1
  target_period: 2
train:
  episodes: 6
  updates_per_step: 1.0
  eval_every: 3
  eval_episodes: 2
  checkpoint_every: 3
evaluate:
  episodes: 2
  vrp_time_limit_s: 0.2
