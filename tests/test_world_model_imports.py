"""The world-model process loads the world model and the bus, nothing of the planner or the
simulator: checked in a fresh interpreter, after its agents are loaded and warmed up."""
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FORBIDDEN = ("l2s.planner", "l2s.sim", "gymnasium", "shapely", "numba", "commonroad")

PROBE = """
import json, sys
import services.world_model.service as service
for world in service.WORLDS:      # each world's shipped agent, loaded and warmed up
    service.Agent(service.checkpoint_for(world, None), "cpu")
print(json.dumps(sorted(sys.modules)))
"""


def test_the_world_model_service_loads_no_planner_and_no_simulator():
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    loaded = json.loads(proc.stdout.splitlines()[-1])
    assert "l2s.world_model.inference" in loaded and "l2s.net.bus" in loaded
    bad = [m for m in loaded if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)]
    assert not bad, bad
