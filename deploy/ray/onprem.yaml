# Ray cluster launcher: an on-prem cluster of machines you already run (provider `local`).
#
#   ray up deploy/ray/onprem.yaml                      # install distpatrol everywhere, start Ray
#   ray submit deploy/ray/onprem.yaml deploy/ray/entrypoint.py -- --config configs/cluster.yaml
#   ray down deploy/ray/onprem.yaml                    # stop Ray on the head (see deploy/README.md)
#
# Run these from the repository root: `file_mounts` copies this checkout (minus what .gitignore
# lists) to ~/distpatrol on every node, and `ray submit` sends only the entrypoint script.
#
# Before the first `ray up`, replace the placeholders:
#   HEAD_IP            private address (or resolvable name) of the head machine
#   WORKER_IP_1, ...   private addresses of the worker machines; one entry per machine
#   DISTPATROL_USER    the account the launcher logs in as over ssh, the same on every machine
# Every machine needs Python 3.11 with venv, rsync, and ssh access from the machine that runs
# `ray up` with the key below. Ray sockets and Zenoh listeners sit on these addresses: keep the
# machines on a private network, never on a public interface.
cluster_name: distpatrol-onprem

provider:
  type: local
  head_ip: HEAD_IP
  worker_ips: [WORKER_IP_1, WORKER_IP_2]

auth:
  ssh_user: DISTPATROL_USER
  ssh_private_key: ~/.ssh/id_ed25519

# Token authentication on every node: `ray up` ships this machine's token (~/.ray/auth_token,
# created on first use, or RAY_AUTH_TOKEN / RAY_AUTH_TOKEN_PATH) to ~/.ray/auth_token on the nodes.
auth_mode: token

# One entry per worker machine; the local provider keeps them all up (min = max = len(worker_ips)).
max_workers: 2

file_mounts:
  ~/distpatrol: .
rsync_exclude:
  - "**/.git"
  - "**/.git/**"
rsync_filter:
  - ".gitignore"

# The same commands on the head and on every worker. torch comes first, from the CPU wheel index
# and pinned, so that installing distpatrol finds it satisfied and never pulls a CUDA build from
# PyPI; the constraints file turns any later attempt to replace it into an error. A GPU machine
# installs the CUDA build instead: swap the first pip line for
#   pip install --index-url https://download.pytorch.org/whl/cu128 torch==2.13.0
# and drop `-c ~/distpatrol/deploy/ray/constraints-cpu.txt` from the next lines.
setup_commands:
  - python3 -m venv ~/.venvs/distpatrol
  - grep -qs '.venvs/distpatrol/bin/activate' ~/.bashrc || echo 'source ~/.venvs/distpatrol/bin/activate' >> ~/.bashrc
  - pip install --quiet --upgrade pip
  - pip install --quiet --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
  - pip install --quiet -c ~/distpatrol/deploy/ray/constraints-cpu.txt 'ray[default]==2.61.0'
  - pip install --quiet -c ~/distpatrol/deploy/ray/constraints-cpu.txt -e ~/distpatrol
  - python -c "import torch, distpatrol; assert torch.version.cuda is None, torch.__version__"

# The dashboard (and with it the Jobs API) stays on the head's loopback: reach it through
# `ray dashboard deploy/ray/onprem.yaml` (an ssh tunnel to 127.0.0.1:8265).
head_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --head --port=6379 --dashboard-host=127.0.0.1 --autoscaling-config=~/ray_bootstrap_config.yaml --disable-usage-stats
worker_start_ray_commands:
  - ray stop
  - ulimit -n 65536; ray start --address=$RAY_HEAD_IP:6379 --disable-usage-stats
