"""Where the shipped agent lies: found from the package, not from the working directory.

A module without imports beyond `os`, so that the command line can name the default without
loading torch. The path holds in a checkout and in an editable install; a plain
`pip install .` copies the package alone, so there (the Docker images) the checkpoint is
named by `--checkpoint` or $L2S_CHECKPOINT.
"""
from __future__ import annotations

import os

REPOSITORY = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_CHECKPOINT = os.path.join(REPOSITORY, "checkpoints", "default")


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
    the agent (default checkpoint if None), the paper's where no agent takes part."""
    from l2s.core.setting import needs_goal

    return agent_domain_of(checkpoint or DEFAULT_CHECKPOINT) if needs_goal(setting) else "paper"
