# syntax=docker/dockerfile:1
# One image per service from one multi-target Dockerfile:
#   docker build --target router|simulator|planner|world_model|world_model-gpu|gateway .
# BASE: any Debian-like image with Python 3.11 and its venv module. The default is the Docker
# Hub image; `make images` (docker/images.sh) builds a registry-free one with debootstrap and
# passes --build-arg BASE=localhost/l2s/base:bookworm.
# Optional build inputs (docker/images.sh provides both; a plain `docker build` works without):
#   docker/wheels/torch-2.13.0*.whl  the CPU torch wheel (else pip fetches the CPU build from
#                                    the PyTorch index; a bare `torch` would be the CUDA build)
#   --secret id=ca_bundle,src=FILE   the CA bundle pip trusts (a TLS-intercepting proxy's CA);
#                                    a secret, so it never lands in a layer
ARG BASE=python:3.11-slim

FROM ${BASE} AS runtime
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv PATH=/opt/venv/bin:$PATH
RUN python3 -m venv /opt/venv \
 && useradd --uid 1000 --create-home l2s && mkdir /data && chown l2s /data
WORKDIR /app

# l2s's own Zenoh router (l2s/net/router.py): zenoh and three small files
FROM runtime AS router
RUN --mount=type=secret,id=ca_bundle \
    if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi; \
    pip install eclipse-zenoh==1.10.2
COPY l2s/__init__.py l2s/
COPY l2s/net/__init__.py l2s/net/router.py l2s/net/
USER l2s
ENV L2S_ZENOH_LISTEN=tcp/0.0.0.0:7447
EXPOSE 7447
CMD ["python", "-m", "l2s.net.router"]

# the venv with every pinned dependency; a compiler only here (polygon3, a commonroad
# dependency, ships no wheel), so the service images carry none
FROM runtime AS builder
RUN apt-get update -qq \
 && apt-get install -y -qq --no-install-recommends gcc libc6-dev \
      $(python3 -c "import sysconfig, os; print('' if os.path.exists(sysconfig.get_paths()['include'] + '/Python.h') else 'python3-dev')") \
 && rm -rf /var/lib/apt/lists/*
RUN --mount=type=bind,source=docker/wheels,target=/wheels --mount=type=secret,id=ca_bundle \
    set -e; if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi; \
    if ls /wheels/torch-2.13.0*.whl >/dev/null 2>&1; then pip install /wheels/torch-2.13.0*.whl; \
    else pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0; fi
# the dependencies from pyproject.toml alone (README.md stubbed), so a source or doc change
# does not reinstall them
COPY pyproject.toml ./
RUN --mount=type=secret,id=ca_bundle \
    set -e; if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi; \
    mkdir l2s services && touch README.md && pip install . && pip uninstall -y -q l2s \
 && rm -rf l2s services build README.md
COPY README.md ./
COPY l2s l2s
COPY services services
COPY proto proto
RUN --mount=type=secret,id=ca_bundle \
    set -e; if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi; \
    pip install --no-deps . && python -c "import l2s.planner.planner, torch; assert not torch.version.cuda"

FROM runtime AS base
COPY --from=builder /opt/venv /opt/venv
COPY pyproject.toml README.md ./
COPY l2s l2s
COPY services services
COPY proto proto
RUN python -m compileall -q l2s services
USER l2s
ENV L2S_ZENOH_MODE=client L2S_ZENOH_CONNECT=tcp/router:7447

FROM base AS simulator
CMD ["python", "-m", "services.simulator"]

FROM base AS planner
CMD ["python", "-m", "services.planner"]

FROM base AS world_model
# each world's shipped agent (l2s/world_model/checkpoints.py); L2S_CHECKPOINT names one for all
COPY --chown=l2s checkpoints/default checkpoints/default
COPY --chown=l2s checkpoints/real checkpoints/real
ENV L2S_CHECKPOINTS=/app/checkpoints
CMD ["python", "-m", "services.world_model"]

FROM base AS world_model-gpu
USER root
# the PyPI wheel of the same torch release is the CUDA build (its CUDA libraries come with it)
RUN --mount=type=secret,id=ca_bundle \
    if [ -s /run/secrets/ca_bundle ]; then export PIP_CERT=/run/secrets/ca_bundle; fi; \
    pip install --force-reinstall --index-url https://pypi.org/simple torch==2.13.0
USER l2s
COPY --chown=l2s checkpoints/default checkpoints/default
COPY --chown=l2s checkpoints/real checkpoints/real
ENV L2S_CHECKPOINTS=/app/checkpoints L2S_DEVICE=cuda
CMD ["python", "-m", "services.world_model"]

FROM base AS gateway
ENV L2S_HOST=0.0.0.0 L2S_PORT=8000 L2S_DB=/data/l2s.db
EXPOSE 8000
CMD ["python", "-m", "services.gateway"]
