"""Gateway settings from environment variables (docs/services.md lists them)."""
from __future__ import annotations

import os
from dataclasses import dataclass

from l2s.net.bus import env_number


@dataclass(frozen=True)
class Settings:
    db_path: str = "l2s.db"
    api_token: str | None = None
    host: str = "127.0.0.1"
    port: int = 8000
    max_body_bytes: int = 10 * 1024 * 1024
    sim_capacity: int = 8
    # quotas (a 4xx names the variable): candidates per cycle a setting may ask for (B<n>:
    # n; RL<k>: (2k+1)^3), scenarios per setting of one suite (a suite has at most 10
    # settings, so at most 10 x this many runs), runs queued at once in total
    max_candidates: int = 2500
    max_suite_n: int = 1000
    max_queued_runs: int = 5000

    @staticmethod
    def from_env() -> "Settings":
        return Settings(
            db_path=os.environ.get("L2S_DB", "l2s.db"),
            api_token=os.environ.get("L2S_API_TOKEN") or None,
            host=os.environ.get("L2S_HOST", "127.0.0.1"),
            port=env_number("L2S_PORT", 8000, int, minimum=1, maximum=65535),
            max_body_bytes=env_number("L2S_MAX_BODY_BYTES", 10 * 1024 * 1024, int, minimum=1024),
            sim_capacity=env_number("L2S_SIM_CONCURRENCY", 8, int, minimum=1),
            max_candidates=env_number("L2S_MAX_CANDIDATES", 2500, int, minimum=1),
            max_suite_n=env_number("L2S_MAX_SUITE_N", 1000, int, minimum=1, maximum=1000),
            max_queued_runs=env_number("L2S_MAX_QUEUED_RUNS", 5000, int, minimum=1),
        )
