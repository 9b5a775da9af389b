# The dynamic algae bloom benchmark: the blooms keep drifting every environment step.
base: algae_bloom.yaml
env:
  dynamic: true
run:
  name: algae_bloom_dynamic
