# The 2-CPU default and the README's main job: an embedded Ray on this machine with the replay
# service, the learner and two env workers (16 lakes each) as actors, Zenoh on 127.0.0.1 between
# them, the fast Q-network. `backend=local` runs the same roles in one process instead.
# Training here departs from the paper's Table 7 where a one-hour CPU budget needs it: a shorter
# horizon (gamma 0.95, 3-step returns), rewards scaled by 0.1 with a Huber loss, and a target copy
# every 1,000 updates instead of every 500 episodes (`configs/reference.yaml` keeps the paper's).
base: shekel.yaml
backend: ray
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
  # the learner samples about one transition per inserted one: on backend ray the replay service's
  # insert credits hold the workers back when it falls behind (backend local keeps its fixed ratio)
  samples_per_insert: 1.0
  error_buffer: 20000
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
  workers: 2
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
