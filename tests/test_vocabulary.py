"""The shared vocabulary: settings parsed once, one list of classes and outcomes, used alike by
the planner, the simulator, the gateway and the wire schemas."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from l2s.core.outcomes import CANDIDATE_CLASSES, EPISODE_OUTCOMES, ERROR
from l2s.core.setting import Setting, SettingError, needs_goal, parse_setting
from l2s.planner.config import PlannerConfig
from l2s.planner.planner import Planner
from l2s.planner.scenes import scene
from l2s.sim.metrics import aggregate, error_summary
from l2s.sim.scenario import DEFAULT_HORIZON

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name, kind, size, candidates, goal", [
    ("B800", "uniform", 800, 800, False), ("B1", "uniform", 1, 1, False),
    ("random", "random", 1, 1, False), ("RL", "neighbourhood", 0, 1, True),
    ("RL2", "neighbourhood", 2, 125, True), ("RL6", "neighbourhood", 6, 2197, True),
    ("RLA", "adaptive", 3, 343, True), ("RLA1", "adaptive", 1, 27, True),
])
def test_a_setting_is_parsed_into_what_every_layer_asks_of_it(name, kind, size, candidates, goal):
    s = parse_setting(name)
    assert s == Setting(name, kind, size)
    assert (s.candidates, s.needs_goal, needs_goal(name)) == (candidates, goal, goal)


@pytest.mark.parametrize("name", ["RLx", "RL7", "rl2", "B0", "B20001", "", None, 800, "RLA0",
                                  "RLA7", "RLAx"])
def test_names_that_only_look_like_settings_are_refused(name):
    with pytest.raises(SettingError, match="setting"):
        needs_goal(name)


def test_the_random_setting_draws_from_the_generator_it_is_given():
    planner, problem = Planner(), scene("straight4")
    draw = lambda rng: planner.plan(problem, "random", rng=rng).goals[0]  # noqa: E731
    same = np.random.default_rng(7)
    first, second = draw(same), draw(same)
    assert not np.array_equal(first, second)            # one generator per run, advancing
    assert np.array_equal(first, draw(np.random.default_rng(7)))
    alone = draw(None)                                   # no generator: config.seed, every call
    assert np.array_equal(alone, draw(None))
    assert np.array_equal(alone, draw(np.random.default_rng(PlannerConfig().seed)))


def _values(doc, key):
    """Every value stored under `key` anywhere in a JSON document."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            if k == key:
                yield v
            yield from _values(v, key)
    elif isinstance(doc, list):
        for v in doc:
            yield from _values(v, key)


def test_wire_schemas_use_the_core_outcomes_and_classes():
    docs = [json.loads(p.read_text()) for p in (REPO / "proto" / "schemas").glob("*.json")]
    enums = [v["enum"] for d in docs for v in _values(d, "outcome") if "enum" in v]
    assert enums and all(e == [*EPISODE_OUTCOMES, ERROR] for e in enums)
    counts = [v["properties"] for d in docs for v in _values(d, "counts") if "properties" in v]
    assert counts and all(list(c) == list(CANDIDATE_CLASSES) for c in counts)


def test_the_suite_table_has_a_rate_per_outcome_and_a_share_per_class():
    row = aggregate("B125", [error_summary("a", "B125", "lost")])
    assert row[f"{ERROR}_rate"] == 1.0
    assert all(row[f"{o}_rate"] == 0.0 for o in EPISODE_OUTCOMES)
    assert list(row["outcome_shares"]) == list(CANDIDATE_CLASSES)
    from services.gateway.schemas import SettingRow

    assert {f"{o}_rate" for o in (*EPISODE_OUTCOMES, ERROR)} <= set(SettingRow.model_fields)


def test_plot_colours_every_candidate_class():
    from l2s.tools.plot import CLASS_COLOURS

    assert set(CLASS_COLOURS) == set(CANDIDATE_CLASSES)


def test_scenario_tables_default_to_the_planner_default_horizon():
    assert DEFAULT_HORIZON == PlannerConfig().horizon


def test_the_gateway_loads_no_planner_module():
    code = ("import sys, services.gateway.service; "
            "print(sorted(m for m in sys.modules if m.startswith('l2s.planner')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "[]"
