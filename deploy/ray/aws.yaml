# Ray cluster launcher on AWS EC2: one CPU head, CPU workers that autoscale, an optional GPU node.
#
#   ray up deploy/ray/aws.yaml
#   ray submit deploy/ray/aws.yaml deploy/ray/entrypoint.py -- --config configs/cluster.yaml
#   ray down deploy/ray/aws.yaml                       # terminates every instance
#
# Run from the repository root with AWS credentials in the environment (boto3 reads them).
# Replace the placeholders first:
#   AMI_ID             an Ubuntu 22.04/24.04 image with Python 3.11 (python3.11-venv) in the region
#   SUBNET_ID          a private subnet; the nodes talk to each other on its addresses
#   SECURITY_GROUP_ID  a group that admits traffic between its own members only, plus ssh from you
# Checkpoints and run folders go to shared storage mounted at the same path on every node
# (EFS here, see the mount in setup_commands and run.out_dir in configs/cluster.yaml).
cluster_name: distpatrol-aws

provider:
  type: aws
  region: eu-west-1
  availability_zone: eu-west-1a
  # ray down terminates the instances instead of keeping them stopped.
  cache_stopped_nodes: false
  use_internal_ips: true
  security_group:
    GroupName: distpatrol-ray

auth:
  ssh_user: ubuntu

auth_mode: token

max_workers: 9
idle_timeout_minutes: 10

available_node_types:
  head:
    resources: {}
    node_config:
      InstanceType: m6i.2xlarge
      ImageId: AMI_ID
      SubnetIds: [SUBNET_ID]
      SecurityGroupIds: [SECURITY_GROUP_ID]
  cpu_worker:
    min_workers: 2
    max_workers: 8
    resources: {}
    node_config:
      InstanceType: c6i.2xlarge
      ImageId: AMI_ID
      SubnetIds: [SUBNET_ID]
      SecurityGroupIds: [SECURITY_GROUP_ID]
  # For `ray.learner_gpus: 1`. This node type installs the CUDA build of torch instead of the CPU
  # one (its worker_setup_commands replace setup_commands and worker_setup_commands on it).
  gpu_worker:
    min_workers: 0
    max_workers: 1
    resources: {}
    node_config:
      InstanceType: g5.xlarge
      ImageId: AMI_ID
      SubnetIds: [SUBNET_ID]
      SecurityGroupIds: [SECURITY_GROUP_ID]
    worker_setup_commands:
      - python3.11 -m venv ~/.venvs/distpatrol
      - grep -qs '.venvs/distpatrol/bin/activate' ~/.bashrc || echo 'source ~/.venvs/distpatrol/bin/activate' >> ~/.bashrc
      - pip install --quiet --upgrade pip
      - pip install --quiet --index-url https://download.pytorch.org/whl/cu128 torch==2.13.0
      - pip install --quiet 'ray[default]==2.61.0'
      - pip install --quiet -e ~/distpatrol
      - python -c "import torch; assert torch.version.cuda is not None, torch.__version__"

head_node_type: head

file_mounts:
  ~/distpatrol: .
rsync_exclude:
  - "**/.git"
  - "**/.git/**"
rsync_filter:
  - ".gitignore"

# Every CPU node: torch from the CPU wheel index first, pinned, so that distpatrol's own install
# finds it satisfied and cannot pull the CUDA build from PyPI (the constraints file makes any
# attempt to replace it fail).
setup_commands:
  - python3.11 -m venv ~/.venvs/distpatrol
  - grep -qs '.venvs/distpatrol/bin/activate' ~/.bashrc || echo 'source ~/.venvs/distpatrol/bin/activate' >> ~/.bashrc
  - pip install --quiet --upgrade pip
  - pip install --quiet --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
  - pip install --quiet -c ~/distpatrol/deploy/ray/constraints-cpu.txt 'ray[default]==2.61.0'
  - pip install --quiet -c ~/distpatrol/deploy/ray/constraints-cpu.txt -e ~/distpatrol
  - python -c "import torch, distpatrol; assert torch.version.cuda is None, torch.__version__"
# Shared storage for run folders (replace EFS_ID; any NFS server works the same way).
initialization_commands:
  - sudo apt-get update -q && sudo apt-get install -yq nfs-common python3.11-venv rsync
  - sudo mkdir -p /mnt/distpatrol && (mountpoint -q /mnt/distpatrol || sudo mount -t nfs4 -o nfsvers=4.1 EFS_ID.efs.eu-west-1.amazonaws.com:/ /mnt/distpatrol)
  - sudo chown ubuntu /mnt/distpatrol
head_setup_commands:
  - pip install --quiet -c ~/distpatrol/deploy/ray/constraints-cpu.txt 'boto3>=1.28'

# The dashboard and Jobs API stay on the head's loopback; `ray dashboard deploy/ray/aws.yaml`
# tunnels them to this machine's 127.0.0.1:8265.
head_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --head --port=6379 --object-manager-port=8076 --dashboard-host=127.0.0.1 --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats
worker_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --object-manager-port=8076 --disable-usage-stats
