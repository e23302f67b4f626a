# Override: the world model on an NVIDIA GPU (needs the NVIDIA container toolkit).
#   docker compose -f compose.yaml -f compose.gpu.yaml up
services:
  world_model:
    image: localhost/l2s/world_model-gpu:${L2S_IMAGE_TAG:-latest}
    build: {context: ., dockerfile: Dockerfile, target: world_model-gpu}
    environment:
      L2S_DEVICE: cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
