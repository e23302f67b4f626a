# syntax=docker/dockerfile:1
# One image per service from one multi-target Dockerfile:
#   docker build --target simulator|planner|world_model|world_model-gpu|gateway .
FROM python:3.11-slim AS base
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
# CPU build of torch from the PyTorch index (PyPI's default wheel bundles CUDA)
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0
COPY pyproject.toml README.md ./
COPY l2s l2s
COPY services services
COPY proto proto
RUN pip install . && python -c "import l2s.planner.planner"
RUN useradd --uid 1000 --create-home l2s && mkdir /data && chown l2s /data
USER l2s
ENV L2S_ZENOH_MODE=client L2S_ZENOH_CONNECT=tcp/router:7447

FROM base AS simulator
CMD ["python", "-m", "services.simulator"]

FROM base AS planner
CMD ["python", "-m", "services.planner"]

FROM base AS world_model
COPY --chown=l2s checkpoints/default checkpoints/default
ENV L2S_CHECKPOINT=checkpoints/default
CMD ["python", "-m", "services.world_model"]

FROM base AS world_model-gpu
USER root
# the PyPI wheel of the same torch release carries the CUDA runtime
RUN pip install --force-reinstall --no-deps torch==2.13.0
USER l2s
COPY --chown=l2s checkpoints/default checkpoints/default
ENV L2S_CHECKPOINT=checkpoints/default L2S_DEVICE=cuda
CMD ["python", "-m", "services.world_model"]

FROM base AS gateway
ENV L2S_HOST=0.0.0.0 L2S_PORT=8000 L2S_DB=/data/l2s.db
EXPOSE 8000
CMD ["python", "-m", "services.gateway"]
