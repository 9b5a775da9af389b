# The distpatrol image for KubeRay (deploy/kuberay/): Ray 2.61.0 on Python 3.11, CPU only.
#   docker build -f deploy/docker/Dockerfile -t ghcr.io/OWNER/distpatrol:0.1.0 .
# Keep the Ray version of this base image, of rayVersion in deploy/kuberay/*.yaml and of the
# cluster YAMLs' setup_commands the same. A GPU image starts from the -gpu base image and installs
# torch from https://download.pytorch.org/whl/cu128 instead, without the CPU constraints file.
FROM rayproject/ray:2.61.0-py311-cpu

WORKDIR /home/ray/distpatrol
COPY --chown=ray:users pyproject.toml README.md ./
COPY --chown=ray:users distpatrol ./distpatrol
COPY --chown=ray:users configs ./configs
COPY --chown=ray:users deploy ./deploy
# torch first, the CPU build, so that distpatrol's install finds it and never pulls CUDA wheels.
RUN pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
 && pip install --no-cache-dir -c deploy/ray/constraints-cpu.txt -e . \
 && python -c "import torch, distpatrol; assert torch.version.cuda is None, torch.__version__"
ENV DISTPATROL_HOME=/home/ray/distpatrol
