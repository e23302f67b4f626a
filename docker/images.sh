#!/usr/bin/env bash
# `make images`: every image compose.yaml runs, from local sources and package registries only
# (no image registry): a Debian bookworm base built with debootstrap and imported, then the
# Dockerfile's targets on top of it. Needs root for debootstrap (the base is built once and
# kept; L2S_REBUILD_BASE=1 builds it again).
# Settings: L2S_ENGINE (podman | docker; default podman), L2S_IMAGE_TAG (default latest),
#   L2S_DEBIAN_MIRROR (default http://deb.debian.org/debian),
#   L2S_CA_BUNDLE (the CA bundle pip trusts in the build; default the machine's),
#   L2S_BASE (skip debootstrap and build on this image instead, e.g. python:3.11-slim),
#   L2S_REBUILD=1 (run the engine's build even for images built from the same inputs).
set -euo pipefail
cd "$(dirname "$0")/.."
ENGINE=${L2S_ENGINE:-podman}
TAG=${L2S_IMAGE_TAG:-latest}
MIRROR=${L2S_DEBIAN_MIRROR:-http://deb.debian.org/debian}
CA=${L2S_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}
PY=${PYTHON:-.venv/bin/python}
BASE=${L2S_BASE:-localhost/l2s/base:bookworm}
TARGETS=(router simulator planner world_model gateway)
t0=$(date +%s)
say() { echo "images: $*" >&2; }
die() { echo "images: FAILED: $*" >&2; exit 1; }
command -v "$ENGINE" >/dev/null || die "no '$ENGINE' on PATH (docker/engine.sh installs podman)"
[ -s "$CA" ] || die "L2S_CA_BUNDLE=$CA: no such file"

# 1. the base image: Debian minbase with Python 3.11, its venv module and the CA certificates
if [ -z "${L2S_BASE:-}" ] && { [ -n "${L2S_REBUILD_BASE:-}" ] || ! "$ENGINE" image inspect "$BASE" >/dev/null 2>&1; }; then
  command -v debootstrap >/dev/null || die "no debootstrap (apt-get install debootstrap)"
  [ "$(id -u)" = 0 ] || die "debootstrap needs root"
  root=$(mktemp -d /var/tmp/l2s-base.XXXXXX)
  trap 'rm -rf "$root"' EXIT
  say "debootstrap bookworm (minbase) from $MIRROR"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    bookworm "$root" "$MIRROR" >"$root.log" 2>&1 || { tail -20 "$root.log" >&2; die "debootstrap failed (log above)"; }
  rm -f "$root.log"
  # lean: no package cache, lists, docs or man pages in the image
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* \
         "$root"/usr/share/doc/* "$root"/usr/share/man/* "$root"/usr/share/info/* \
         "$root"/usr/share/locale/* "$root"/var/log/*.log "$root"/var/cache/debconf/*-old
  tar -C "$root" -c . | "$ENGINE" import --change 'CMD ["python3"]' - "$BASE" >/dev/null \
    || die "$ENGINE import failed"
  rm -rf "$root"; trap - EXIT
  say "base $BASE imported ($(( $(date +%s) - t0 )) s)"
fi

# 2. the CPU torch wheel this machine keeps (pip's find-links), handed to the build
mkdir -p docker/wheels
if ! ls docker/wheels/torch-2.13.0+cpu*.whl >/dev/null 2>&1; then
  # pip's own configuration says where this machine keeps it (e.g. find-links /opt/wheels)
  for py in "$PY" python3; do
    if command -v "$py" >/dev/null && "$py" -m pip --version >/dev/null 2>&1; then
      "$py" -m pip download --quiet --no-deps --only-binary=:all: -d docker/wheels \
        "torch==2.13.0" >&2 || say "pip download torch==2.13.0 failed (above)"
      break
    fi
  done
  # only the CPU build; anything else (PyPI's CUDA wheel) is removed and the build falls back
  # to the PyTorch CPU index
  find docker/wheels -name 'torch-*.whl' ! -name 'torch-2.13.0+cpu*' -delete
fi
if ls docker/wheels/torch-2.13.0+cpu*.whl >/dev/null 2>&1; then
  say "torch wheel: $(basename docker/wheels/torch-2.13.0+cpu*.whl)"
else
  say "no CPU torch wheel on this machine: the build fetches it from the PyTorch CPU index"
fi

# 3. the service images (the Dockerfile's shared stages are built once and cached). An image
# whose label says it was built from exactly these inputs (sources, Dockerfile, checkpoints,
# wheel, base image) is kept as it is: checking the engine's layer cache costs a minute or
# more per target on a 2-core machine.
base_id=$("$ENGINE" image inspect --format '{{.Id}}' "$BASE" 2>/dev/null || echo "$BASE")
inputs=$( { echo "$base_id"; tar -c --sort=name --mtime=@0 --owner=0 --group=0 --numeric-owner \
  --exclude=__pycache__ --exclude='*.pyc' --exclude=replay.npz --exclude=train_state.pt \
  Dockerfile pyproject.toml README.md l2s services proto checkpoints/default checkpoints/real \
  docker/wheels; } \
  | sha256sum | cut -c1-16)
for target in "${TARGETS[@]}"; do
  t1=$(date +%s)
  have=$("$ENGINE" image inspect --format '{{index .Config.Labels "l2s.inputs"}}' \
         "localhost/l2s/$target:$TAG" 2>/dev/null || true)
  if [ "$have" = "$inputs" ] && [ -z "${L2S_REBUILD:-}" ]; then
    say "localhost/l2s/$target:$TAG is up to date (inputs $inputs)"; continue
  fi
  "$ENGINE" build --quiet --build-arg "BASE=$BASE" --secret "id=ca_bundle,src=$CA" \
    --label "l2s.inputs=$inputs" \
    --target "$target" -t "localhost/l2s/$target:$TAG" . >/dev/null \
    || die "building target $target failed (rerun: $ENGINE build --target $target --build-arg BASE=$BASE .)"
  say "localhost/l2s/$target:$TAG built ($(( $(date +%s) - t1 )) s)"
done
"$ENGINE" images --format '{{.Repository}}:{{.Tag}} {{.Size}}' | grep '^localhost/l2s/' | sort >&2
say "done in $(( $(date +%s) - t0 )) s"
