# `docker compose up`: the Zenoh router and the four l2s services as Zenoh clients.
# Only the gateway's HTTP port is published. GPU for the world model:
#   docker compose -f compose.yaml -f compose.gpu.yaml up
name: l2s

x-l2s-service: &l2s-service
  restart: unless-stopped
  environment: &l2s-env
    L2S_ZENOH_MODE: client
    L2S_ZENOH_CONNECT: tcp/router:7447
    L2S_LOG_LEVEL: info
  depends_on:
    router:
      condition: service_started

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    restart: unless-stopped

  simulator:
    <<: *l2s-service
    build: {context: ., dockerfile: Dockerfile, target: simulator}
    environment:
      <<: *l2s-env
      L2S_SIM_CONCURRENCY: "8"
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "simulator"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    deploy:
      replicas: 1

  planner:
    <<: *l2s-service
    build: {context: ., dockerfile: Dockerfile, target: planner}
    environment:
      <<: *l2s-env
      L2S_PLANNER_THREADS: "1"
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "planner"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    deploy:
      replicas: 1

  world_model:
    <<: *l2s-service
    build: {context: ., dockerfile: Dockerfile, target: world_model}
    environment:
      <<: *l2s-env
      L2S_TORCH_THREADS: "1"
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "world_model"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 30s

  gateway:
    <<: *l2s-service
    build: {context: ., dockerfile: Dockerfile, target: gateway}
    environment:
      <<: *l2s-env
      L2S_HOST: 0.0.0.0
      L2S_PORT: "8000"
      L2S_DB: /data/l2s.db
      L2S_API_TOKEN: ${L2S_API_TOKEN:-}
    ports:
      - "${L2S_GATEWAY_PORT:-8000}:8000"
    volumes:
      - l2s-data:/data
    depends_on:
      router:
        condition: service_started
      simulator:
        condition: service_healthy
      planner:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "gateway"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s

volumes:
  l2s-data: {}
