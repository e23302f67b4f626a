"""Writing result files (benchmarks, evaluations, reports): one place, JSON, parents made."""
from __future__ import annotations

import json
import os


def write_json(path: str, obj, indent: int = 1) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(obj, fh, indent=indent)
        fh.write("\n")


def read_jsonl(path: str | None) -> list[dict]:
    """The records of a resumable run's log (one JSON object per line); a missing file is
    empty, and a line cut by an interrupted run is skipped."""
    if not path or not os.path.exists(path):
        return []
    records = []
    with open(path) as fh:
        for line in fh:
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return records
