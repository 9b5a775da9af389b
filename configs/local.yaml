# The 2-CPU default: one machine, 16 lakes per vectorized environment.
base: shekel.yaml
env:
  batch: 16
simulate:
  episodes: 16
  epsilon: 0.3
run:
  name: local
  seed: 0
