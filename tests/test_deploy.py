"""compose.yaml and the Dockerfile, checked offline (the real deployment: deploy/tests, run by
`make compose-test`)."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def compose(*files):
    exe = shutil.which("docker-compose", path=str(BIN)) or shutil.which("docker-compose")
    assert exe, "docker-compose (PyPI compose-go) is not installed"
    args = [exe]
    for f in files:
        args += ["-f", str(REPO / f)]
    return subprocess.run(args + ["config", "-q"], capture_output=True, text=True, cwd=REPO)


def test_compose_config_is_valid_for_compose_v2():
    for files in (("compose.yaml",), ("compose.yaml", "compose.gpu.yaml"),
                  ("compose.yaml", "compose.open.yaml")):
        proc = compose(*files)
        assert proc.returncode == 0, proc.stderr


def resolved(*files, env=None) -> dict:
    exe = shutil.which("docker-compose", path=str(BIN)) or shutil.which("docker-compose")
    args = [exe] + [a for f in files for a in ("-f", str(REPO / f))] + ["config"]
    clean = {k: v for k, v in __import__("os").environ.items() if not k.startswith("L2S_")}
    proc = subprocess.run(args, capture_output=True, text=True, cwd=REPO,
                          env={**clean, **(env or {})})
    assert proc.returncode == 0, proc.stderr
    return yaml.safe_load(proc.stdout)["services"]


def test_compose_runs_the_secure_bus_by_default_and_open_on_request():
    secure = resolved("compose.yaml")
    assert secure["router"]["environment"]["L2S_ZENOH_CONFIG"] == "/etc/l2s/zenoh/router.json5"
    for name in ("simulator", "planner", "world_model", "gateway"):
        env = secure[name]["environment"]
        assert env["L2S_ZENOH_USER"] == name          # each logs in as its role (l2s bus-config)
        assert env["L2S_ZENOH_PASSWORD_FILE"] == f"/etc/l2s/zenoh/{name}.password"
        assert any(v["target"] == "/etc/l2s/zenoh" and v["read_only"]
                   and v["source"].endswith("deploy/zenoh/local") for v in secure[name]["volumes"])
    opened = resolved("compose.yaml", "compose.open.yaml")
    assert opened["router"]["environment"]["L2S_ZENOH_CONFIG"] == ""
    for name in ("simulator", "planner", "world_model", "gateway"):
        assert opened[name]["environment"]["L2S_ZENOH_USER"] == ""


def test_compose_files_match_the_compose_spec_schema():
    exe = shutil.which("check-jsonschema", path=str(BIN)) or shutil.which("check-jsonschema")
    proc = subprocess.run([exe, "--builtin-schema", "vendor.compose-spec", "compose.yaml",
                           "compose.gpu.yaml"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_build_contexts_targets_and_topology():
    doc = yaml.safe_load((REPO / "compose.yaml").read_text())
    gpu = yaml.safe_load((REPO / "compose.gpu.yaml").read_text())
    dockerfile = (REPO / "Dockerfile").read_text()
    targets = set(re.findall(r"^FROM \S+ AS (\S+)$", dockerfile, flags=re.M))
    services = doc["services"]
    # every image is one of the Dockerfile's targets, built locally (no registry needed)
    assert services["router"]["build"]["target"] == "router"
    for name in ("router", "simulator", "planner", "world_model", "gateway"):
        svc = services[name]
        assert svc["image"].startswith(f"localhost/l2s/{svc['build']['target']}:")
        assert svc["build"]["args"]["BASE"]
        assert "healthcheck" in svc
    for name in ("simulator", "planner", "world_model", "gateway"):
        svc = services[name]
        assert svc["depends_on"]["router"]["condition"] == "service_healthy"
        build = svc["build"]
        assert (REPO / build["context"]).is_dir()
        assert (REPO / build["context"] / build["dockerfile"]).is_file()
        assert build["target"] in targets
        assert svc["environment"]["L2S_ZENOH_MODE"] == "client"
        assert "router:7447" in svc["environment"]["L2S_ZENOH_CONNECT"]
        assert "healthcheck" in svc
    # only the gateway publishes a port; its database lives on a volume
    published = [n for n, s in services.items() if s.get("ports")]
    assert published == ["gateway"]
    assert any("/data" in v for v in services["gateway"]["volumes"]) and "l2s-data" in doc["volumes"]
    deps = services["gateway"]["depends_on"]
    assert deps["simulator"]["condition"] == "service_healthy"
    assert deps["planner"]["condition"] == "service_healthy"
    assert services["simulator"]["deploy"]["replicas"] >= 1
    dev = gpu["services"]["world_model"]["deploy"]["resources"]["reservations"]["devices"][0]
    assert dev["capabilities"] == ["gpu"] and gpu["services"]["world_model"]["build"]["target"] in targets
    # everything the images copy exists
    for line in re.findall(r"^COPY (?!--from)(?:--\S+ )?(.+)$", dockerfile, flags=re.M):
        for src in line.split()[:-1]:
            assert (REPO / src).exists(), src
    # the base comes from a build arg (a registry-free one from make images, or python:3.11-slim)
    assert re.search(r"^ARG BASE=\S+$", dockerfile, flags=re.M)
    assert re.search(r"^FROM \$\{BASE\} AS runtime$", dockerfile, flags=re.M)


def test_router_image_runs_l2s_router_module():
    dockerfile = (REPO / "Dockerfile").read_text()
    router = dockerfile.split("AS router", 1)[1].split("\nFROM ", 1)[0]
    assert 'CMD ["python", "-m", "l2s.net.router"]' in router and "USER l2s" in router
