# The authors' public code where its choices change the numbers (REFERENCE_SPEC.md §2):
# - idleness starts at 1 on every cell (the paper: 0);
# - 4-channel observation: a fading own trail of the last 10 waypoints, other agents, idleness,
#   importance (the navigation-map channel is commented out in that code);
# - reward 100 * (sum dw / S) * (sum omega_hat / S + omega0) with a fleet-wide scalar S and
#   omega0 = 0.1 (the paper's Eq. 8 uses a per-cell redundancy rho instead);
# - coverage by a Euclidean disc of radius 2 (13 cells) instead of graph distance;
# - consensus only keeps landing cells distinct (d_safe = 1), and checks the landings only, not the
#   boats' distance along their moves (env.consensus_whole_move: false);
# - the VAE-UNet's estimate is one prior draw, not the mean of several, and keeps the network's value at
#   measured cells;
# - the VAE-UNet is trained at a constant learning rate (the project decays it along a cosine);
# - with env.benchmark=algae_bloom, the authors' static algae bloom: 1-4 particle clouds at their reset,
#   binary occupancy, not normalised (REFERENCE_SPEC §3.2). It has no dynamic variant: the dynamic algae
#   bloom needs benchmark.algae_model=paper.
# Defects of that code are not reproduced: moves never end on fractional positions or on land,
# diagonal moves are checked at their real landing cell, the agent is visible in its own first
# observation, and finished agents are not re-sampled.
base: shekel.yaml
env:
  idleness_start: 1.0
  observation: reference
  trail_length: 10
  reward: reference
  omega0: 0.1
  coverage: euclidean
  kappa: 2.0
  d_safe: 1.0
  consensus_whole_move: false
  vae_samples: 1
  vae_keep_measured: false
benchmark:
  algae_model: reference
vae:
  lr_schedule: constant
run:
  name: reference
