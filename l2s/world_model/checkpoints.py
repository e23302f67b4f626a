"""Where the shipped agents lie: found from the package, not from the working directory.

Two agents ship, one per world (docs/world_model.md, "The default agent of each world"):
`checkpoints/default` for the synthetic suite (trained there, proposing in the paper's
domain) and `checkpoints/real` for CommonRoad files (fine-tuned on the pool's train side,
proposing in the scene's domain). Each is the better of the two in its own world, and
neither is as good in the other's: one agent for both lost synthetic strict success with
every fine-tune tried. Naming a checkpoint (`--checkpoint`, $L2S_CHECKPOINT) makes it the
agent of every run, as before.

A module without imports beyond `os`, so that the command line can name the defaults
without loading torch. The path holds in a checkout and in an editable install; a plain
`pip install .` copies the package alone, so there (the Docker images) the folder holding
both is named by $L2S_CHECKPOINTS (or one checkpoint by `--checkpoint` / $L2S_CHECKPOINT).
"""
from __future__ import annotations

import os

REPOSITORY = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_CHECKPOINT = os.path.join(REPOSITORY, "checkpoints", "default")

# the worlds a run can be in, and the folder under the checkpoints' folder of each one's agent
WORLDS = ("synthetic", "commonroad")
WORLD_AGENTS = {"synthetic": "default", "commonroad": "real"}


def checkpoints_folder() -> str:
    """$L2S_CHECKPOINTS, else the checkout's checkpoints/."""
    return os.environ.get("L2S_CHECKPOINTS") or os.path.join(REPOSITORY, "checkpoints")


def default_checkpoint(world: str) -> str:
    """The shipped agent of `world` ("synthetic" or "commonroad"). A folder without the
    real-traffic agent (an older checkout or image) gives the synthetic one for both."""
    if world not in WORLDS:
        raise ValueError(f"world must be one of {WORLDS}, got {world!r}")
    folder = checkpoints_folder()
    path = os.path.join(folder, WORLD_AGENTS[world])
    if world != "synthetic" and not os.path.exists(os.path.join(path, "model.pt")):
        return os.path.join(folder, WORLD_AGENTS["synthetic"])
    return path


def checkpoint_for(world: str, checkpoint: str | None) -> str:
    """The checkpoint a run in `world` uses: the one named, else the world's default."""
    return checkpoint or default_checkpoint(world)


def agent_domain_of(checkpoint: str) -> str:
    """Where the checkpoint's agent proposes on CommonRoad runs ("paper" or "scene"), from
    the environment its config.json records; "paper" for runs before the choice existed."""
    import json

    path = os.path.join(checkpoint, "config.json")
    if not os.path.exists(path):
        return "paper"
    with open(path) as fh:
        return json.load(fh).get("env", {}).get("agent_domain", "paper")


def agent_domain_for(setting: str, checkpoint: str | None) -> str:
    """The agent domain a run of `setting` records: its checkpoint's where the setting asks
    the agent (the synthetic suite's default if None), the paper's where no agent takes
    part."""
    from l2s.core.setting import needs_goal

    if not needs_goal(setting):
        return "paper"
    return agent_domain_of(checkpoint_for("synthetic", checkpoint))


def first_burn_in_of(checkpoint: str) -> int:
    """How many more times a run's first observation is filtered before the checkpoint's
    agent proposes (`inference.BatchProposer`): config.json's "inference" / "first_burn_in",
    a choice measured per agent and written beside its weights; 0 (the model's own first
    step) where the file or the entry is missing. `checkpoint`: its folder or its model.pt."""
    import json

    folder = checkpoint if os.path.isdir(checkpoint) else os.path.dirname(checkpoint)
    path = os.path.join(folder, "config.json")
    if not os.path.exists(path):
        return 0
    with open(path) as fh:
        value = json.load(fh).get("inference", {}).get("first_burn_in", 0)
    return checked_burn_in(value, f"{path}: inference.first_burn_in")


def checked_burn_in(value, name: str) -> int:
    """`value` if it is a whole number of passes >= 0, else a ValueError naming `name`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be a whole number >= 0, got {value!r}")
    return value
