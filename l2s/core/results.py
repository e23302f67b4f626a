"""Writing result files (benchmarks, evaluations, reports): one place, JSON, parents made."""
from __future__ import annotations

import json
import os


def write_json(path: str, obj, indent: int = 1) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(obj, fh, indent=indent)
        fh.write("\n")
