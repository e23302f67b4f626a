"""deploy/k8s: every manifest valid against the Kubernetes schemas (offline: the schemas ship
in the kubernetes-validate package), and wired like compose.yaml."""
from pathlib import Path

import kubernetes_validate
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
K8S = REPO / "deploy" / "k8s"
VERSION = "1.37.0"


def documents(path: Path) -> list[dict]:
    return [d for d in yaml.safe_load_all(path.read_text()) if d]


FILES = sorted(K8S.rglob("*.yaml"))
ALL = {(f.relative_to(K8S).as_posix(), i): d for f in FILES for i, d in enumerate(documents(f))}


def find(kind: str, name: str, where: str = "") -> dict:
    hits = [d for (f, _), d in ALL.items() if d["kind"] == kind and d["metadata"]["name"] == name
            and f.startswith(where) and (where or "/" not in f)]
    assert len(hits) == 1, (kind, name, where, len(hits))
    return hits[0]


def env(container: dict) -> dict:
    return {e["name"]: e.get("value") for e in container.get("env", [])}


def test_manifests_exist():
    assert len(FILES) >= 8 and len(ALL) >= 10


@pytest.mark.parametrize("key", sorted(ALL), ids=lambda k: f"{k[0]}#{k[1]}")
def test_manifest_is_valid_against_the_kubernetes_schema(key):
    kubernetes_validate.validate(ALL[key], VERSION, strict=True)   # raises with the field


def test_the_validator_rejects_a_broken_manifest():
    bad = yaml.safe_load(yaml.safe_dump(find("Deployment", "simulator")))
    bad["spec"]["replicas"] = "two"
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, VERSION, strict=True)
    bad = yaml.safe_load(yaml.safe_dump(find("Deployment", "planner")))
    bad["spec"]["template"]["spec"]["containers"][0]["imagePullPolicy_typo"] = "Always"
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(bad, VERSION, strict=True)


def test_topology_matches_compose():
    router = find("Service", "router")
    assert router["spec"]["ports"][0]["port"] == 7447
    assert router["spec"]["selector"] == find("Deployment", "router")["spec"]["selector"]["matchLabels"]
    workloads = [find("Deployment", n) for n in ("simulator", "planner", "world-model")]
    workloads.append(find("StatefulSet", "gateway"))
    for w in workloads + [find("Deployment", "router")]:
        pod = w["spec"]["template"]["spec"]
        assert pod["securityContext"]["runAsNonRoot"] is True
        assert w["spec"]["selector"]["matchLabels"].items() <= w["spec"]["template"]["metadata"]["labels"].items()
        for c in pod["containers"]:
            assert c["image"].startswith("localhost/l2s/")
    for w in workloads:
        c = w["spec"]["template"]["spec"]["containers"][0]
        assert env(c)["L2S_ZENOH_MODE"] == "client"
        assert env(c)["L2S_ZENOH_CONNECT"] == "tcp/router:7447"
    assert find("Deployment", "simulator")["spec"]["replicas"] >= 2
    assert find("Deployment", "planner")["spec"]["replicas"] >= 2
    # the gateway's database on a claim, mounted where L2S_DB points
    gw = find("StatefulSet", "gateway")
    c = gw["spec"]["template"]["spec"]["containers"][0]
    assert env(c)["L2S_DB"].startswith("/data/")
    claim = gw["spec"]["volumeClaimTemplates"][0]["metadata"]["name"]
    assert {"name": claim, "mountPath": "/data"} in c["volumeMounts"]
    assert find("Service", "gateway")["spec"]["ports"][0]["port"] == 8000


def test_zenoh_config_and_credentials_are_mounted():
    cm = find("ConfigMap", "l2s-zenoh")
    assert "router.json5" in cm["data"]
    router = find("Deployment", "router")["spec"]["template"]["spec"]
    c = router["containers"][0]
    mount = next(m for m in c["volumeMounts"] if m["name"] == "zenoh-config")
    assert env(c)["L2S_ZENOH_CONFIG"] == f"{mount['mountPath']}/router.json5"
    assert {"name": "zenoh-config", "configMap": {"name": "l2s-zenoh"}} in router["volumes"]
    secret = find("Secret", "l2s-zenoh-credentials")
    assert "credentials.txt" in secret["stringData"]
    for name in ("simulator", "planner", "world-model", "router"):
        vols = find("Deployment", name)["spec"]["template"]["spec"]["volumes"]
        assert any(v.get("secret", {}).get("secretName") == "l2s-zenoh-credentials" for v in vols)


def test_router_config_map_is_a_config_the_router_accepts(tmp_path, monkeypatch):
    from l2s.net.router import build_config

    path = tmp_path / "router.json5"
    path.write_text(find("ConfigMap", "l2s-zenoh")["data"]["router.json5"])
    monkeypatch.setenv("L2S_ZENOH_CONFIG", str(path))
    monkeypatch.delenv("L2S_ZENOH_LISTEN", raising=False)
    _, endpoints = build_config()
    assert endpoints == ["tcp/0.0.0.0:7447"]


def test_gpu_variant_requests_a_gpu_and_replaces_the_cpu_world_model():
    gpu = find("Deployment", "world-model", where="gpu/")
    c = gpu["spec"]["template"]["spec"]["containers"][0]
    assert c["resources"]["limits"]["nvidia.com/gpu"] == 1
    assert c["image"].startswith("localhost/l2s/world_model-gpu:")
    assert env(c)["L2S_DEVICE"] == "cuda"
    assert find("Deployment", "world-model")["metadata"]["namespace"] == gpu["metadata"]["namespace"]
