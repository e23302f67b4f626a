#!/usr/bin/env bash
# The container engine for `make images` and compose on a machine without Docker: Debian's
# podman with runc, serving the Docker API on a unix socket for the `docker-compose` binary
# (PyPI compose-go). Idempotent: installs what is missing (as root), writes the podman
# settings this machine kind needs, starts `podman system service` unless it already answers.
# Prints `export DOCKER_HOST=unix://SOCKET` on stdout; fails with the reason otherwise.
#   L2S_PODMAN_SOCK  the socket (default /run/l2s-podman/podman.sock)
set -euo pipefail
SOCK=${L2S_PODMAN_SOCK:-/run/l2s-podman/podman.sock}
die() { echo "engine: FAILED: $*" >&2; exit 1; }
say() { echo "engine: $*" >&2; }

need=()
# netavark sets up container networks by running iptables (not a dependency of Debian's
# package; a machine without it fails a build's first RUN with "netavark: No such file")
for pair in podman:podman runc:runc debootstrap:debootstrap netavark:netavark aardvark-dns:aardvark-dns iptables:iptables; do
  pkg=${pair%%:*}; dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  [ "$(id -u)" = 0 ] || die "missing Debian packages ${need[*]}: run as root or 'sudo apt-get install ${need[*]}'"
  say "apt-get install ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  { apt-get update -qq && apt-get install -y -qq --no-install-recommends "${need[@]}"; } >/tmp/l2s-engine-apt.log 2>&1 \
    || { tail -20 /tmp/l2s-engine-apt.log >&2; die "apt-get install ${need[*]} failed (log above)"; }
fi

# crun's setrlimit(RLIMIT_NOFILE) is refused and it rejects a hybrid cgroup layout: runc, no
# default ulimits. A drop-in, so an operator's own containers.conf stays as it is.
conf=/etc/containers/containers.conf.d/50-l2s.conf
want='[containers]
default_ulimits = []

[engine]
runtime = "runc"

[network]
network_backend = "netavark"'
if [ "$(cat "$conf" 2>/dev/null)" != "$want" ]; then
  [ "$(id -u)" = 0 ] || die "cannot write $conf (not root)"
  mkdir -p "$(dirname "$conf")" && printf '%s\n' "$want" >"$conf"
  say "wrote $conf"
fi

ping() { curl -fsS --max-time 3 --unix-socket "$SOCK" http://d/_ping >/dev/null 2>&1; }
if ! ping; then
  mkdir -p "$(dirname "$SOCK")"; rm -f "$SOCK"
  log="$(dirname "$SOCK")/service.log"
  nohup podman system service --time=0 "unix://$SOCK" >"$log" 2>&1 &
  echo $! >"$(dirname "$SOCK")/service.pid"
  for _ in $(seq 1 60); do ping && break; kill -0 "$(cat "$(dirname "$SOCK")/service.pid")" 2>/dev/null || break; sleep 0.5; done
  ping || { tail -20 "$log" >&2; die "podman system service does not answer on $SOCK (log above)"; }
  say "podman system service on $SOCK (pid $(cat "$(dirname "$SOCK")/service.pid"))"
fi

# podman runs healthchecks from systemd timers; without systemd (containers, CI machines) no
# check would ever run and `depends_on: service_healthy` would wait forever. The ticker runs
# each running container's healthcheck every L2S_HEALTH_TICK seconds instead.
if [ ! -d /run/systemd/system ]; then
  tick="$(dirname "$SOCK")/healthd.pid"
  if ! { [ -s "$tick" ] && kill -0 "$(cat "$tick")" 2>/dev/null; }; then
    nohup "$(cd "$(dirname "$0")" && pwd)/healthd.sh" >"$(dirname "$SOCK")/healthd.log" 2>&1 &
    echo $! >"$tick"
    say "no systemd: healthcheck ticker started (pid $(cat "$tick"))"
  fi
fi
echo "export DOCKER_HOST=unix://$SOCK"
