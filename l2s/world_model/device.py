"""Where the world model runs: device choice and moving replayed batches onto it.

A module of its own so that inference (the world-model service) needs none of training's
imports (the environment, the scenario generator, the planner).
"""
from __future__ import annotations

import numpy as np
import torch


def select_device(name: str | None) -> torch.device:
    """cuda when asked for or available (never hard-coded); a clear error if absent."""
    if name in (None, "", "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device: cuda requested but torch sees no CUDA device")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ValueError(f"device must be cpu or cuda, got {name!r}")
    return torch.device(name)


def to_torch(batch: dict[str, np.ndarray], device) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(v, device=device) for k, v in batch.items()}


def set_torch_threads(n: int | None = None) -> int:
    """Torch's intra-op threads for inference: `n`, else $L2S_TORCH_THREADS, else 1. One
    observation (or a batch of a few dozen) is too small to split, and a second thread's
    OpenMP pool spins on a machine whose cores are taken (docs/planner.md, "Threads").
    Training sets its own count (all cores: a dedicated job)."""
    if n is None:
        import os

        raw = os.environ.get("L2S_TORCH_THREADS", "").strip()
        n = int(raw) if raw.isdigit() and int(raw) > 0 else 1
    torch.set_num_threads(max(1, int(n)))
    return torch.get_num_threads()
