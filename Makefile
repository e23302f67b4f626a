# The two commands a new user needs: `make up` (the main job) and `make test`.
# Both create .venv/ and install the pinned project first if needed.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install browser test up bench clean clean-numba engine images compose-test bus-secrets

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip==26.3"
	# torch first: the pinned CPU build (a bare `torch` would pull a multi-GB CUDA build)
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -e ".[dev,peers]"   # peers: tests/test_bench_peers.py
	touch $(STAMP)

# the viewer's browser test (tests/test_ui.py) drives Debian's chromium; it fails, never
# skips, without it, so `make test` installs it on a fresh machine (as root, from Debian)
browser:
	@test -x /usr/bin/chromium || { \
	  if [ "$$(id -u)" != 0 ]; then echo "make test needs /usr/bin/chromium: run 'sudo apt-get install chromium'" >&2; exit 1; fi; \
	  DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; }

test: install browser
	$(BIN)/python -m pytest -q

# L2S_API_TOKEN in the environment reaches the gateway (writes need it); UP_ARGS: more
# `l2s up` options, e.g. make up UP_ARGS="--port 8080 --zenoh-port 7448"
UP_ARGS ?=
up: install
	$(BIN)/l2s up $(UP_ARGS)

bench: install
	$(BIN)/l2s bench planner --json artifacts/bench_planner.json

# the container deployment (docs/deploy.md): podman with its Docker API on a socket (root
# installs it from Debian), every image compose.yaml runs built from local sources, and the
# real compose stack tested end to end (fails with the reason when the engine cannot start)
PODMAN_SOCK ?= /run/l2s-podman/podman.sock
engine:
	L2S_PODMAN_SOCK=$(PODMAN_SOCK) docker/engine.sh >/dev/null

# the secure bus of compose.yaml: router config, user table and one password per role,
# owned by the containers' user (uid 1000) when made as root; made once, kept (rm -r to renew)
ZENOH_LOCAL := deploy/zenoh/local
$(ZENOH_LOCAL)/router.json5: | install
	$(BIN)/l2s bus-config --out $(ZENOH_LOCAL) --dictionary-path /etc/l2s/zenoh/users.txt \
	  --roles simulator,planner,world_model,gateway,tool $$([ "$$(id -u)" = 0 ] && echo --owner 1000)
bus-secrets: $(ZENOH_LOCAL)/router.json5

images: install bus-secrets
	@if [ "$${L2S_ENGINE:-podman}" = podman ]; then L2S_PODMAN_SOCK=$(PODMAN_SOCK) docker/engine.sh >/dev/null; fi
	PYTHON=$(BIN)/python docker/images.sh

compose-test: images
	@t0=$$(date +%s); \
	DOCKER_HOST=$${DOCKER_HOST:-unix://$(PODMAN_SOCK)} $(BIN)/python -m pytest -q -s -p no:cacheprovider deploy/tests; rc=$$?; \
	echo "compose-test: $$(( $$(date +%s) - t0 )) s after the images"; exit $$rc

clean: clean-numba
	rm -rf $(VENV) artifacts .pytest_cache

clean-numba:
	find l2s services -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
