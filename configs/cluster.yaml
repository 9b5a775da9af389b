# A multi-node run on a Ray cluster that runs already: the training of configs/local.yaml with
# eight env workers, each role a Ray actor wherever the cluster has room.
#
#   python deploy/ray/entrypoint.py --config configs/cluster.yaml   (under ray submit, ray job submit, a RayJob)
#
# How the roles on different nodes reach each other over Zenoh is the entrypoint's business: by
# default it opens a Zenoh router on the node it runs on and adds transport.mode=client and
# transport.router=tcp/<that node's address>:7447 (deploy/README.md, "Zenoh across hosts").
# Running `distpatrol train --config configs/cluster.yaml` directly needs those two overrides
# (a zenohd with deploy/zenoh/router.json5 as the router); the loopback defaults below only suit
# a cluster of one machine and never listen beyond it.
base: local.yaml
backend: ray
run:
  name: cluster
  # Shared storage mounted at this same path on every node: the learner writes checkpoints on its
  # own node and the driver reads them back for the final evaluation (deploy/README.md).
  out_dir: /mnt/distpatrol/runs
ray:
  address: auto
  worker_cpus: 1.0
  replay_cpus: 1.0
  learner_cpus: 2.0
  placement: PACK
train:
  workers: 8
transport:
  mode: peer
  host: 127.0.0.1
metrics:
  host: 127.0.0.1
