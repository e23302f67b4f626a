"""A map-disjoint train/validation split of a folder of CommonRoad benchmark files.

Files that share a map (the same lanelet network, recorded at other times or with another
planning problem) share a side of the split, so validation measures driving on roads the agent
never trained on. A CommonRoad benchmark ID reads COUNTRY_LOCATION-MAP_CONFIG_..., e.g.
DEU_Muc-2_2_T-1: location DEU_Muc, map DEU_Muc-2. The split is stratified by location:
within each, the maps are ordered by the SHA-256 of their ID and the first quarter (rounded,
at least one where a location has two or more maps) go to validation; a location with one map
trains. It depends only on the file names, so it reproduces on every machine and needs no
stored list (`l2s pool-split` prints and writes it).
"""
from __future__ import annotations

import hashlib
import os
import re

VALIDATION_SHARE = 0.25
SIDES = ("train", "validation")

_BENCHMARK_ID = re.compile(r"^(?P<location>[A-Z]{3}_[A-Za-z0-9]+)-(?P<map>\d+)_\d+_")


def map_of(file_name: str) -> tuple[str, str]:
    """(location, map) of a benchmark file name; ValueError naming the file otherwise."""
    base = os.path.basename(file_name)
    m = _BENCHMARK_ID.match(base)
    if m is None:
        raise ValueError(f"{base}: not a CommonRoad benchmark ID "
                         "(COUNTRY_LOCATION-MAP_CONFIG_..., e.g. DEU_Muc-2_2_T-1.xml), so its "
                         "map is unknown and it cannot be split map-disjointly")
    return m["location"], f"{m['location']}-{m['map']}"


def xml_names(directory: str) -> list[str]:
    """The CommonRoad files of a folder, by name (sorted); ValueError if there is none."""
    names = sorted(f for f in os.listdir(directory) if f.endswith(".xml"))
    if not names:
        raise ValueError(f"no CommonRoad .xml file in {directory}")
    return names


def _order(map_id: str) -> str:
    return hashlib.sha256(map_id.encode()).hexdigest()


def validation_maps(maps_by_location: dict[str, set[str]]) -> set[str]:
    """The maps that go to validation: per location, the first quarter by hash order."""
    held: set[str] = set()
    for maps in maps_by_location.values():
        if len(maps) < 2:
            continue
        k = max(1, round(VALIDATION_SHARE * len(maps)))
        held.update(sorted(maps, key=_order)[:k])
    return held


def split_files(files: list[str]) -> dict[str, list[str]]:
    """{"train": [...], "validation": [...]}: `files` (paths or names) by the side of their
    map, each side in the order given."""
    located = [(f, *map_of(f)) for f in files]
    by_location: dict[str, set[str]] = {}
    for _, location, map_id in located:
        by_location.setdefault(location, set()).add(map_id)
    held = validation_maps(by_location)
    out: dict[str, list[str]] = {side: [] for side in SIDES}
    for f, _, map_id in located:
        out["validation" if map_id in held else "train"].append(f)
    return out


def describe(files: list[str]) -> dict:
    """The split as a record: per side the maps and file names (for pool_split.json)."""
    sides = split_files(files)
    return {"rule": f"map-disjoint, per location the first {VALIDATION_SHARE:.0%} of maps by "
                    "SHA-256 of the map ID (at least one where a location has >= 2 maps)",
            **{side: {"maps": sorted({map_of(f)[1] for f in sides[side]}),
                      "files": [os.path.basename(f) for f in sides[side]]} for side in SIDES}}
