"""The architecture as tests: a library with layers, and thin processes that load only what
they run (docs/architecture.md).

The import-direction check reads every `import` statement of the library (AST, so a lazy
import inside a function counts too); the load check imports each service's entry module in
a fresh interpreter and looks at `sys.modules`.
"""
import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# which library layers each layer may import (besides itself); the CLI and tools sit on top
ALLOWED = {
    "core": set(),
    "net": {"core"},
    "planner": {"core"},
    "sim": {"core", "planner"},
    "world_model": {"core", "planner", "sim"},     # training drives the simulator env
    "tools": {"core", "net", "planner", "sim", "world_model"},
}


def imported_modules(path: Path) -> set[str]:
    """Absolute module names a source file imports, anywhere in the file."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def library_files():
    return sorted(p for p in (REPO / "l2s").rglob("*.py"))


def test_the_library_never_imports_the_services():
    offenders = {str(p.relative_to(REPO)): sorted(m for m in imported_modules(p)
                                                  if m.split(".")[0] == "services")
                 for p in library_files()}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_each_layer_imports_only_the_layers_below_it():
    wrong = {}
    for p in library_files():
        rel = p.relative_to(REPO / "l2s").parts
        if len(rel) < 2 or rel[0] not in ALLOWED:
            continue                                  # l2s/__init__.py, l2s/cli.py
        layer = rel[0]
        bad = sorted(m for m in imported_modules(p)
                     if m.startswith("l2s.") and m.split(".")[1] in ALLOWED
                     and m.split(".")[1] not in ALLOWED[layer] | {layer})
        if bad:
            wrong[str(p.relative_to(REPO))] = bad
    assert wrong == {}


def test_the_import_scan_sees_lazy_imports(tmp_path):
    """The scan must not be fooled by an import inside a function (it would then pass on a
    library that imports services at call time)."""
    f = tmp_path / "lazy.py"
    f.write_text("def f():\n    from services.planner.service import main\n    import l2s.sim.env\n")
    assert {"services.planner.service", "l2s.sim.env"} <= imported_modules(f)


def loaded_modules(entry: str) -> set[str]:
    code = (f"import json, sys; import {entry}; "
            "print(json.dumps(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def under(mods: set[str], *prefixes: str) -> list[str]:
    return sorted(m for m in mods if any(m == p or m.startswith(p + ".") for p in prefixes))


@pytest.mark.parametrize("entry, forbidden", [
    # the world model batches observations and runs the network: no planner kernels, no
    # simulator environment (nor what only the environment needs)
    ("services.world_model.service", ("l2s.planner", "l2s.sim.env", "l2s.sim.episode",
                                      "l2s.sim.generator", "gymnasium", "shapely", "numba")),
    # the gateway stores and dispatches: no planner, no torch
    ("services.gateway.service", ("l2s.planner", "l2s.world_model", "torch")),
    # the planner plans: no network, no simulator
    ("services.planner.service", ("l2s.sim", "l2s.world_model", "torch", "gymnasium")),
    # the simulator drives episodes: no network
    ("services.simulator.service", ("l2s.world_model", "torch", "gymnasium")),
])
def test_each_service_loads_only_what_it_runs(entry, forbidden):
    mods = loaded_modules(entry)
    assert entry in mods                      # the probe really imported the service
    assert under(mods, *forbidden) == []
