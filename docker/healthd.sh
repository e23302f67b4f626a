#!/usr/bin/env bash
# Runs the healthchecks of running podman containers every L2S_HEALTH_TICK seconds (default 5):
# podman schedules them with systemd timers, and a machine without systemd has none.
# Started by docker/engine.sh; stop it with `kill $(cat /run/l2s-podman/healthd.pid)`.
set -u
TICK=${L2S_HEALTH_TICK:-5}
while true; do
  for c in $(podman ps -q --filter health=starting; podman ps -q --filter health=healthy; \
             podman ps -q --filter health=unhealthy); do
    podman healthcheck run "$c" >/dev/null 2>&1 &
  done
  wait
  sleep "$TICK"
done
