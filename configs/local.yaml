# The 2-CPU default: one machine, 16 lakes per vectorized environment, the fast Q-network.
# Training here departs from the paper's Table 7 where a one-hour CPU budget needs it: a shorter
# horizon (gamma 0.95, 3-step returns), rewards scaled by 0.1 with a Huber loss, and a target copy
# every 1,000 updates instead of every 500 episodes (`configs/reference.yaml` keeps the paper's).
base: shekel.yaml
env:
  batch: 16
  reward_scale: 0.1
simulate:
  episodes: 16
  epsilon: 0.3
replay:
  capacity: 200000
  min_size: 5000
  n_step: 3
agent:
  network: fast
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_fraction: 0.5
learner:
  lr: 0.0004
  batch_size: 64
  gamma: 0.95
  loss: huber
  target_update: hard
  target_period: 1000
  target_unit: updates
  grad_clip: 10.0
  threads: 2
train:
  episodes: 6000
  updates_per_step: 1.0
  eval_every: 500
  eval_episodes: 32
  checkpoint_every: 1000
evaluate:
  episodes: 100
run:
  name: local
  seed: 0
