"""The pool's train/validation split is map-disjoint, reproducible and stratified by location;
the committed record is the split the code computes; bad names and options are refused."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from l2s.sim.pool_split import describe, map_of, split_files

REPO = Path(__file__).resolve().parents[1]
POOL = REPO.parent / "shared" / "scenarios" / "commonroad-pool"
FILES = sorted(f for f in os.listdir(POOL) if f.endswith(".xml"))


def l2s(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "l2s.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=REPO)


@pytest.mark.parametrize("name, location, map_id", [
    ("DEU_Muc-2_2_T-1.xml", "DEU_Muc", "DEU_Muc-2"),
    ("USA_US101-27_1_T-1.xml", "USA_US101", "USA_US101-27"),
    ("/some/dir/RUS_Bicycle-9_1_T-1.xml", "RUS_Bicycle", "RUS_Bicycle-9"),
    ("ZAM_Merge-1_1_T-1.xml", "ZAM_Merge", "ZAM_Merge-1"),
])
def test_the_map_is_read_from_the_benchmark_id(name, location, map_id):
    assert map_of(name) == (location, map_id)


@pytest.mark.parametrize("name", ["upload.xml", "DEU_Muc_2_T-1.xml", "deu_Muc-2_2_T-1.xml"])
def test_a_name_that_is_no_benchmark_id_is_refused_naming_the_file(name):
    with pytest.raises(ValueError, match=f"{name}: not a CommonRoad benchmark ID"):
        map_of(name)


def test_no_map_lies_on_both_sides_and_every_file_on_one():
    sides = split_files(FILES)
    assert sorted(sides["train"] + sides["validation"]) == FILES
    maps = {side: {map_of(f)[1] for f in files} for side, files in sides.items()}
    assert not maps["train"] & maps["validation"]
    assert 0.15 <= len(sides["validation"]) / len(FILES) <= 0.35


def test_every_location_with_two_maps_is_validated_and_trained_on():
    sides = split_files(FILES)
    maps: dict[str, set] = {}
    for f in FILES:
        location, map_id = map_of(f)
        maps.setdefault(location, set()).add(map_id)
    for location, ids in maps.items():
        on = {side for side, files in sides.items() if any(map_of(f)[0] == location
                                                            for f in files)}
        assert on == ({"train", "validation"} if len(ids) >= 2 else {"train"}), location


def test_the_split_depends_on_the_names_alone_not_their_order():
    assert split_files(FILES[::-1]) == {k: v[::-1] for k, v in split_files(FILES).items()}


def test_the_committed_split_is_the_one_the_code_computes():
    with open(REPO / "docs" / "pool_split.json") as fh:
        assert json.load(fh) == describe(FILES)


def test_eval_runs_one_side_of_a_folder(tmp_path):
    """Two files of one location and two maps: one trains, one validates."""
    for name in ("DEU_A9-1_2_T-1.xml", "DEU_A9-2_1_T-1.xml"):
        (tmp_path / name).write_bytes((POOL / name).read_bytes())
    held = split_files(["DEU_A9-1_2_T-1.xml", "DEU_A9-2_1_T-1.xml"])["validation"]
    res = l2s("eval", "--setting", "B125", "--scenario", str(tmp_path), "--split", "validation",
              "--quiet", "--json", str(tmp_path / "v.json"))
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "v.json") as fh:
        rows = json.load(fh)["episodes_detail"]
    assert [r["file"] for r in rows] == held


@pytest.mark.parametrize("args, message", [
    (["eval", "--split", "validation"], "--split: needs --scenario DIR"),
    (["eval", "--split", "test"], "invalid choice"),
    (["pool-split", "--scenario", "/no/such/dir"], "--scenario: /no/such/dir is not a folder"),
])
def test_bad_split_options_are_refused_naming_the_option(args, message):
    res = l2s(*args)
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr


def test_a_folder_of_files_without_benchmark_ids_cannot_be_split(tmp_path):
    (tmp_path / "upload.xml").write_bytes((POOL / FILES[0]).read_bytes())
    res = l2s("pool-split", "--scenario", str(tmp_path))
    assert res.returncode == 2 and "upload.xml: not a CommonRoad benchmark ID" in res.stderr


def test_the_real_traffic_checkpoint_saw_the_train_side_alone():
    """checkpoints/mixed (docs/world_model.md): every pool file it drove, or refused, is on
    the train side, every train file is accounted for, and it proposes in the scene domain."""
    from l2s.world_model.checkpoints import agent_domain_of

    with open(REPO / "checkpoints" / "mixed" / "config.json") as fh:
        record = json.load(fh)
    real = record["real_traffic"]
    assert real["split"] == "train" and real["envs"] == 4
    assert not set(real["files"]) & set(real["refused"])
    assert set(real["files"]) | set(real["refused"]) == set(split_files(FILES)["train"])
    assert agent_domain_of(str(REPO / "checkpoints" / "mixed")) == "scene"
    assert record["init"]["checkpoint"].endswith("checkpoints/default")


def test_the_agent_for_real_traffic_saw_the_train_side_alone_and_began_from_mixed():
    """checkpoints/real (docs/world_model.md): trained on from checkpoints/mixed with the
    proposal within reach, 8 environments on the train side's files, none from validation."""
    from l2s.world_model.checkpoints import agent_domain_of

    with open(REPO / "checkpoints" / "real" / "config.json") as fh:
        record = json.load(fh)
    real = record["real_traffic"]
    assert real["split"] == "train" and real["envs"] == 8
    assert not set(real["files"]) & set(split_files(FILES)["validation"])
    assert set(real["files"]) | set(real["refused"]) == set(split_files(FILES)["train"])
    assert agent_domain_of(str(REPO / "checkpoints" / "real")) == "scene"
    assert record["init"]["checkpoint"].endswith("checkpoints/mixed")
