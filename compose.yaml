# `docker compose up`: l2s's Zenoh router and the four l2s services as Zenoh clients.
# Images: `make images` builds them all from local sources (podman or Docker; no image
# registry needed); with Docker, `docker compose up --build` builds them from this file too.
# Only the gateway's HTTP port is published. GPU for the world model:
#   docker compose -f compose.yaml -f compose.gpu.yaml up
# The bus is authenticated and access-controlled by default (docs/security.md): `make images`
# writes the router's config, its user table and one password per role with
# `l2s bus-config` into ./deploy/zenoh/local (git-ignored; L2S_ZENOH_DIR picks another
# folder), mounted read-only at /etc/l2s/zenoh; each service logs in as its role. An open
# bus instead: docker compose -f compose.yaml -f compose.open.yaml up
name: l2s

x-zenoh-dir: &zenoh-dir "${L2S_ZENOH_DIR:-./deploy/zenoh/local}:/etc/l2s/zenoh:ro"

x-l2s-service: &l2s-service
  restart: unless-stopped
  environment: &l2s-env
    L2S_ZENOH_MODE: client
    L2S_ZENOH_CONNECT: tcp/router:7447
    L2S_LOG_LEVEL: info
  volumes:
    - *zenoh-dir
  depends_on:
    router:
      condition: service_healthy

services:
  router:
    image: localhost/l2s/router:${L2S_IMAGE_TAG:-latest}
    build:
      context: .
      dockerfile: Dockerfile
      target: router
      args: {BASE: "${L2S_BASE:-python:3.11-slim}"}
    restart: unless-stopped
    environment:
      L2S_ZENOH_LISTEN: tcp/0.0.0.0:7447
      L2S_ZENOH_CONFIG: ${L2S_ROUTER_CONFIG-/etc/l2s/zenoh/router.json5}
    volumes:
      - *zenoh-dir
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.router", "--probe"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 10s

  simulator:
    <<: *l2s-service
    image: localhost/l2s/simulator:${L2S_IMAGE_TAG:-latest}
    build:
      context: .
      dockerfile: Dockerfile
      target: simulator
      args: {BASE: "${L2S_BASE:-python:3.11-slim}"}
    environment:
      <<: *l2s-env
      L2S_SIM_CONCURRENCY: "8"
      L2S_ZENOH_USER: ${L2S_SIMULATOR_USER-simulator}
      L2S_ZENOH_PASSWORD_FILE: ${L2S_SIMULATOR_PASSWORD_FILE-/etc/l2s/zenoh/simulator.password}
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "simulator"]
      interval: 10s
      timeout: 10s
      retries: 10
      start_period: 20s
    deploy:
      replicas: 1

  planner:
    <<: *l2s-service
    image: localhost/l2s/planner:${L2S_IMAGE_TAG:-latest}
    build:
      context: .
      dockerfile: Dockerfile
      target: planner
      args: {BASE: "${L2S_BASE:-python:3.11-slim}"}
    environment:
      <<: *l2s-env
      L2S_PLANNER_THREADS: "1"
      L2S_ZENOH_USER: ${L2S_PLANNER_USER-planner}
      L2S_ZENOH_PASSWORD_FILE: ${L2S_PLANNER_PASSWORD_FILE-/etc/l2s/zenoh/planner.password}
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "planner"]
      interval: 10s
      timeout: 10s
      retries: 10
      start_period: 30s
    deploy:
      replicas: 1

  world_model:
    <<: *l2s-service
    image: localhost/l2s/world_model:${L2S_IMAGE_TAG:-latest}
    build:
      context: .
      dockerfile: Dockerfile
      target: world_model
      args: {BASE: "${L2S_BASE:-python:3.11-slim}"}
    environment:
      <<: *l2s-env
      L2S_TORCH_THREADS: "1"
      L2S_ZENOH_USER: ${L2S_WORLD_MODEL_USER-world_model}
      L2S_ZENOH_PASSWORD_FILE: ${L2S_WORLD_MODEL_PASSWORD_FILE-/etc/l2s/zenoh/world_model.password}
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "world_model"]
      interval: 10s
      timeout: 10s
      retries: 10
      start_period: 30s

  gateway:
    <<: *l2s-service
    image: localhost/l2s/gateway:${L2S_IMAGE_TAG:-latest}
    build:
      context: .
      dockerfile: Dockerfile
      target: gateway
      args: {BASE: "${L2S_BASE:-python:3.11-slim}"}
    environment:
      <<: *l2s-env
      L2S_HOST: 0.0.0.0
      L2S_PORT: "8000"
      L2S_DB: /data/l2s.db
      L2S_API_TOKEN: ${L2S_API_TOKEN:-}
      L2S_ZENOH_USER: ${L2S_GATEWAY_USER-gateway}
      L2S_ZENOH_PASSWORD_FILE: ${L2S_GATEWAY_PASSWORD_FILE-/etc/l2s/zenoh/gateway.password}
    ports:
      - "${L2S_GATEWAY_PORT:-8000}:8000"
    volumes:
      - l2s-data:/data
      - *zenoh-dir
    depends_on:
      router:
        condition: service_healthy
      simulator:
        condition: service_healthy
      planner:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-m", "l2s.net.healthcheck", "gateway"]
      interval: 10s
      timeout: 5s
      retries: 10
      start_period: 20s

volumes:
  l2s-data: {}
