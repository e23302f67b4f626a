"""SQLite persistence of runs, their per-cycle statistics and suites (WAL journal).

Everything the gateway accepted is written here before the HTTP reply, so a gateway
restart loses nothing: queued runs are dispatched after the restart, dispatched runs'
results are pulled from the simulators' outboxes. A run's scenario is kept as the `start`
message carries it (MessagePack, the CommonRoad XML binary), so dispatch forwards it as is.
"""
from __future__ import annotations

import json
import sqlite3
import threading
import time

import msgpack

from l2s.core.outcomes import ERROR
from l2s.net import messages
from l2s.net.wire import to_jsonable

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
  id TEXT PRIMARY KEY, suite_id TEXT, setting TEXT NOT NULL, scenario TEXT NOT NULL,
  replan_steps INTEGER NOT NULL DEFAULT 1, status TEXT NOT NULL, outcome TEXT, reason TEXT,
  simulator TEXT, planner TEXT, scenario_name TEXT, created_at REAL NOT NULL,
  dispatched_at REAL, finished_at REAL, summary TEXT, trajectory TEXT, attempts INTEGER DEFAULT 0
);
CREATE INDEX IF NOT EXISTS runs_status ON runs(status);
CREATE INDEX IF NOT EXISTS runs_suite ON runs(suite_id);
CREATE TABLE IF NOT EXISTS cycles (
  run_id TEXT NOT NULL, cycle INTEGER NOT NULL, stats TEXT NOT NULL,
  PRIMARY KEY (run_id, cycle)
);
CREATE TABLE IF NOT EXISTS deliveries (
  run_id TEXT NOT NULL, simulator TEXT NOT NULL, started_at REAL NOT NULL,
  PRIMARY KEY (run_id, simulator, started_at)
);
CREATE TABLE IF NOT EXISTS candidates (
  run_id TEXT NOT NULL, cycle INTEGER NOT NULL, message BLOB NOT NULL,
  PRIMARY KEY (run_id, cycle)
);
CREATE TABLE IF NOT EXISTS suites (
  id TEXT PRIMARY KEY, settings TEXT NOT NULL, suite TEXT NOT NULL, n INTEGER NOT NULL,
  seed INTEGER NOT NULL, created_at REAL NOT NULL
);
"""
RUN_COLUMNS = ("id", "suite_id", "setting", "scenario", "replan_steps", "status", "outcome",
               "reason", "simulator", "planner", "scenario_name", "created_at", "dispatched_at",
               "finished_at", "summary", "trajectory", "attempts", "keep_candidates")
MAX_CANDIDATE_CYCLES = 5000     # per run: a misbehaving publisher cannot fill the disk


def _json(obj) -> str:
    return json.dumps(to_jsonable(obj), default=float)


def pack_scenario(spec: dict) -> bytes:
    """A `start` message's scenario (messages.generated_/commonroad_scenario) as stored."""
    return msgpack.packb(messages.read_scenario(spec), use_bin_type=True)


def unpack_scenario(stored: bytes | str) -> dict:
    """The stored scenario in its wire form; rows written before it was stored so (JSON of
    the HTTP request's scenario) are converted."""
    if isinstance(stored, str):
        old = json.loads(stored)
        if "commonroad_xml" in old:
            return messages.commonroad_scenario(xml=old["commonroad_xml"], name=old.get("name"))
        return messages.generated_scenario(suite=old["suite"], seed=old["seed"],
                                           index=old["index"])
    return messages.read_scenario(msgpack.unpackb(stored, raw=False))


class Storage:
    def __init__(self, path: str):
        self.path = path
        self.lock = threading.RLock()
        self.db = sqlite3.connect(path, check_same_thread=False, isolation_level=None,
                                  timeout=30.0)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)
        columns = {r[1] for r in self.db.execute("PRAGMA table_info(runs)")}
        if "keep_candidates" not in columns:      # a database written before the viewer
            self.db.execute("ALTER TABLE runs ADD COLUMN keep_candidates INTEGER NOT NULL"
                            " DEFAULT 0")

    def close(self) -> None:
        with self.lock:
            self.db.close()

    def _rows(self, sql: str, args=()) -> list[dict]:
        with self.lock:
            cur = self.db.execute(sql, args)
            names = [c[0] for c in cur.description]
            return [dict(zip(names, row)) for row in cur.fetchall()]

    # ---------------------------------------------------------------- writes
    def add_runs(self, runs: list[dict], suite: dict | None = None) -> None:
        now = time.time()
        with self.lock:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                if suite:
                    self.db.execute("INSERT INTO suites VALUES (?, ?, ?, ?, ?, ?)",
                                    (suite["id"], json.dumps(suite["settings"]), suite["suite"],
                                     suite["n"], suite["seed"], now))
                self.db.executemany(
                    "INSERT INTO runs (id, suite_id, setting, scenario, replan_steps, status,"
                    " scenario_name, created_at, keep_candidates)"
                    " VALUES (?, ?, ?, ?, ?, 'queued', ?, ?, ?)",
                    [(r["id"], r.get("suite_id"), r["setting"], pack_scenario(r["scenario"]),
                      r.get("replan_steps", 1), r.get("scenario_name"), now,
                      int(bool(r.get("keep_candidates")))) for r in runs])
                self.db.execute("COMMIT")
            except Exception:
                self.db.execute("ROLLBACK")
                raise

    def mark_running(self, run_id: str, simulator: str) -> None:
        with self.lock:
            self.db.execute("UPDATE runs SET status='running', simulator=?, dispatched_at=?,"
                            " attempts=attempts+1 WHERE id=? AND status='queued'",
                            (simulator, time.time(), run_id))

    def mark_failed(self, run_id: str, reason: str) -> None:
        with self.lock:
            self.db.execute("UPDATE runs SET status='failed', outcome='rejected', reason=?,"
                            " finished_at=? WHERE id=? AND status IN ('queued', 'running')",
                            (reason, time.time(), run_id))

    def requeue(self, run_ids: list[str], max_attempts: int = 3) -> None:
        """Back to the queue, unless it was already dispatched max_attempts times."""
        with self.lock:
            self.db.executemany(
                "UPDATE runs SET status='failed', outcome='error', finished_at=?, reason="
                "'lost by its simulator ' || attempts || ' times' WHERE id=? AND"
                " status='running' AND attempts>=?",
                [(time.time(), i, max_attempts) for i in run_ids])
            self.db.executemany("UPDATE runs SET status='queued', simulator=NULL WHERE id=?"
                                " AND status='running'", [(i,) for i in run_ids])

    def store_result(self, body: dict) -> bool:
        """Store a run's result once (True if new); every delivery is recorded so a run
        served twice would show up in `deliveries`."""
        run_id = str(body["run_id"])
        with self.lock:
            self.db.execute("BEGIN IMMEDIATE")
            try:
                self.db.execute("INSERT OR IGNORE INTO deliveries VALUES (?, ?, ?)",
                                (run_id, str(body.get("simulator")), float(body.get("started_at", 0))))
                cur = self.db.execute("SELECT status FROM runs WHERE id=?", (run_id,)).fetchone()
                if cur is None or cur[0] in ("finished", "failed"):
                    self.db.execute("COMMIT")
                    return False
                outcome = body.get("outcome")
                status = "failed" if outcome == ERROR else "finished"
                summary = body.get("summary") or {}
                self.db.execute(
                    "UPDATE runs SET status=?, outcome=?, reason=?, simulator=?, planner=?,"
                    " scenario_name=?, finished_at=?, summary=?, trajectory=? WHERE id=?",
                    (status, outcome, body.get("reason") or "", body.get("simulator"),
                     body.get("planner"), body.get("scenario"), float(body.get("finished_at", time.time())),
                     _json(summary), _json(body.get("trajectory") or {}), run_id))
                self.db.executemany("INSERT OR REPLACE INTO cycles VALUES (?, ?, ?)",
                                    [(run_id, i, _json(c)) for i, c in
                                     enumerate(body.get("cycles") or [])])
                self.db.execute("COMMIT")
                return True
            except Exception:
                self.db.execute("ROLLBACK")
                raise

    def store_candidates(self, run_id: str, cycle: int, message: bytes) -> bool:
        """Keep one cycle's `candidates` message as it came (MessagePack), only for a run
        that asked for it and only up to MAX_CANDIDATE_CYCLES cycles (True if stored)."""
        if not 0 <= int(cycle) < MAX_CANDIDATE_CYCLES:
            return False
        with self.lock:
            cur = self.db.execute(
                "INSERT OR REPLACE INTO candidates SELECT ?, ?, ? WHERE EXISTS"
                " (SELECT 1 FROM runs WHERE id=? AND keep_candidates=1)",
                (run_id, int(cycle), bytes(message), run_id))
            return cur.rowcount > 0

    # ----------------------------------------------------------------- reads
    def run(self, run_id: str) -> dict | None:
        rows = self._rows("SELECT * FROM runs WHERE id=?", (run_id,))
        return _with_scenario(rows)[0] if rows else None

    def runs(self, status: str | None = None, suite_id: str | None = None, limit: int = 100,
             offset: int = 0) -> list[dict]:
        sql, args = "SELECT id, suite_id, setting, status, outcome, reason, simulator, planner," \
                    " scenario_name, created_at, finished_at, keep_candidates FROM runs" \
                    " WHERE 1=1", []
        if status:
            sql += " AND status=?"
            args.append(status)
        if suite_id:
            sql += " AND suite_id=?"
            args.append(suite_id)
        sql += " ORDER BY created_at, id LIMIT ? OFFSET ?"
        return self._rows(sql, (*args, limit, offset))

    def queued(self, limit: int) -> list[dict]:
        return _with_scenario(self._rows("SELECT id, setting, scenario, replan_steps,"
                                         " keep_candidates FROM runs"
                                         " WHERE status='queued' ORDER BY created_at, id LIMIT ?",
                                         (limit,)))

    def running(self) -> list[dict]:
        return self._rows("SELECT id, simulator, dispatched_at FROM runs WHERE status='running'")

    def cycles(self, run_id: str) -> list[dict]:
        return [json.loads(r["stats"]) for r in
                self._rows("SELECT stats FROM cycles WHERE run_id=? ORDER BY cycle", (run_id,))]

    def candidate_cycles(self, run_id: str) -> list[int]:
        return [r["cycle"] for r in self._rows("SELECT cycle FROM candidates WHERE run_id=?"
                                               " ORDER BY cycle", (run_id,))]

    def candidates(self, run_id: str, cycle: int) -> bytes | None:
        rows = self._rows("SELECT message FROM candidates WHERE run_id=? AND cycle=?",
                          (run_id, int(cycle)))
        return rows[0]["message"] if rows else None

    def candidate_bytes(self, run_id: str) -> int:
        """What a run's stored candidate sets take (the messages' bytes)."""
        return int(self._rows("SELECT COALESCE(SUM(LENGTH(message)), 0) AS n FROM candidates"
                              " WHERE run_id=?", (run_id,))[0]["n"])

    def suites(self, limit: int = 100) -> list[dict]:
        """The newest suites first, each with its runs counted by status."""
        rows = self._rows("SELECT * FROM suites ORDER BY created_at DESC, id LIMIT ?", (limit,))
        for row in rows:
            row["settings"] = json.loads(row["settings"])
            row["progress"] = {r["status"]: r["n"] for r in self._rows(
                "SELECT status, COUNT(*) AS n FROM runs WHERE suite_id=? GROUP BY status",
                (row["id"],))}
        return rows

    def suite(self, suite_id: str) -> dict | None:
        rows = self._rows("SELECT * FROM suites WHERE id=?", (suite_id,))
        return rows[0] if rows else None

    def suite_runs(self, suite_id: str) -> list[dict]:
        return self._rows("SELECT id, setting, status, outcome, reason, scenario_name, summary"
                          " FROM runs WHERE suite_id=?"
                          " ORDER BY created_at, id", (suite_id,))

    def counts(self) -> dict[str, int]:
        rows = self._rows("SELECT status, COUNT(*) AS n FROM runs GROUP BY status")
        return {r["status"]: r["n"] for r in rows}

    def deliveries(self, run_id: str) -> int:
        return self._rows("SELECT COUNT(*) AS n FROM deliveries WHERE run_id=?", (run_id,))[0]["n"]


def _with_scenario(rows: list[dict]) -> list[dict]:
    for row in rows:
        row["scenario"] = unpack_scenario(row["scenario"])
    return rows
