# The static algae bloom benchmark (paper §5.1): blooms simulated for a random period, then frozen.
base: shekel.yaml
env:
  benchmark: algae_bloom
  dynamic: false
benchmark:
  max_blooms: 6
  dt: 0.05
  algae_model: paper  # reference: the authors' generator (static only, REFERENCE_SPEC §3.2)
run:
  name: algae_bloom
