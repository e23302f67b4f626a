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

    @staticmethod
    def from_env() -> "Settings":
        return Settings(
            db_path=os.environ.get("L2S_DB", "l2s.db"),
            api_token=os.environ.get("L2S_API_TOKEN") or None,
            host=os.environ.get("L2S_HOST", "127.0.0.1"),
            port=env_number("L2S_PORT", 8000, int, minimum=1, maximum=65535),
            max_body_bytes=env_number("L2S_MAX_BODY_BYTES", 10 * 1024 * 1024, int, minimum=1024),
            sim_capacity=env_number("L2S_SIM_CONCURRENCY", 8, int, minimum=1),
        )
