"""Who may say what on the bus: the role table and the Zenoh router configuration built from it.

Every key a service publishes, subscribes, queries, answers or declares a liveliness token on
is listed here once, per role (read off l2s/net/messages.py and services/*). The router's
`access_control` block and its user/password table are generated from this table, so the rules
cannot drift from the roles: default deny, and for each user

- ingress (what the router accepts from that user's session): exactly what the role sends;
- egress (what the router forwards to it): what the role receives, plus the declarations
  (subscribers, queryables, liveliness tokens) under `l2s/**`, which carry names, not data,
  and which a client needs to see before it sends (write-side filtering).

A user is bound to one role and, for the roles whose keys name their replica (a simulator's
queryables `l2s/sim/<replica>/...`, the sender chunk of per-run keys
`l2s/run/<id>/<topic>/<replica>`, every role's liveliness token), to one replica, or to any
(`replica="*"`) where replicas are not known in advance (a compose scale-out). Which replica
owns a run is the services' part: the gateway stores a result only from the simulator the
run was dispatched to; the simulator applies plans only from the planner it assigned; the
planner and the world model take a run's messages only from the simulator that sent its
first one (first one wins), the world model only from live simulators.

Access control holds only where every session goes through the router: services must run in
client mode (peers open direct links the router never sees). `Stack(secure=True)` does so.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from l2s.net.bus import PREFIX, REPLICA_RE

# message kinds of Zenoh 1.x access control (ingress: from the session; egress: to it)
DECLARATIONS = ("declare_subscriber", "declare_queryable", "liveliness_token",
                "declare_liveliness_subscriber")

_RUN = f"{PREFIX}/run/*"
_SIM = f"{PREFIX}/sim/{{replica}}"
_ALIVE = f"{PREFIX}/alive"


@dataclass(frozen=True)
class Role:
    """What one service sends (ingress) and receives (egress), by Zenoh message kind.
    `{replica}` in a key stands for the user's replica (or `*`)."""
    sends: dict[str, tuple[str, ...]]
    receives: dict[str, tuple[str, ...]]


ROLES: dict[str, Role] = {
    "simulator": Role(
        sends={
            "declare_queryable": (f"{_SIM}/start", f"{_SIM}/results", f"{_SIM}/ack",
                                  f"{_SIM}/scene/*"),
            "reply": (f"{_SIM}/start", f"{_SIM}/results", f"{_SIM}/ack", f"{_SIM}/scene/*"),
            # per-run puts carry the sender's replica as their last chunk (l2s.net.bus.run_keys)
            "put": (f"{_RUN}/scene/{{replica}}", f"{_RUN}/observation/{{replica}}",
                    f"{_RUN}/result/{{replica}}"),
            "declare_subscriber": (f"{_RUN}/plan/*",),
            "liveliness_token": (f"{_ALIVE}/simulator/{{replica}}",),
        },
        receives={
            # queries may be wildcards (the gateway polls l2s/sim/*/results); the replies,
            # under the replica's own keys, are what is bound to the replica
            "query": (f"{PREFIX}/sim/*/start", f"{PREFIX}/sim/*/results", f"{PREFIX}/sim/*/ack",
                      f"{PREFIX}/sim/*/scene/*"),
            "put": (f"{_RUN}/plan/*",),
        }),
    "planner": Role(
        sends={
            "put": (f"{_RUN}/plan/{{replica}}", f"{_RUN}/candidates/{{replica}}"),
            "declare_subscriber": (f"{_RUN}/scene/*", f"{_RUN}/observation/*", f"{_RUN}/goal/*",
                                   f"{_RUN}/result/*"),
            "query": (f"{PREFIX}/sim/*/scene/*",),
            "liveliness_token": (f"{_ALIVE}/planner/{{replica}}",),
        },
        receives={
            "put": (f"{_RUN}/scene/*", f"{_RUN}/observation/*", f"{_RUN}/goal/*",
                    f"{_RUN}/result/*"),
            "reply": (f"{PREFIX}/sim/*/scene/*",),
        }),
    "world_model": Role(
        sends={
            "put": (f"{_RUN}/goal/{{replica}}",),
            "declare_subscriber": (f"{_RUN}/observation/*", f"{_RUN}/result/*"),
            "liveliness_token": (f"{_ALIVE}/world_model/{{replica}}",),
        },
        receives={
            "put": (f"{_RUN}/observation/*", f"{_RUN}/result/*"),
        }),
    "gateway": Role(
        sends={
            "query": (f"{PREFIX}/sim/*/start", f"{PREFIX}/sim/*/results", f"{PREFIX}/sim/*/ack"),
            "declare_subscriber": (f"{_RUN}/candidates/*", f"{_RUN}/plan/*", f"{_RUN}/result/*"),
            "liveliness_token": (f"{_ALIVE}/gateway/{{replica}}",),
        },
        receives={
            "reply": (f"{PREFIX}/sim/*/start", f"{PREFIX}/sim/*/results",
                      f"{PREFIX}/sim/*/ack"),
            "put": (f"{_RUN}/candidates/*", f"{_RUN}/plan/*", f"{_RUN}/result/*"),
        }),
    # users' own subscribers (a notebook watching runs, l2s-healthcheck): read only
    "tool": Role(
        sends={
            "declare_subscriber": (f"{PREFIX}/**",),
        },
        receives={
            "put": (f"{PREFIX}/**",),
        }),
}

# every user may watch who is alive (names only: the peer views, l2s/net/healthcheck.py)
COMMON = [
    {"id": "alive-watch", "messages": ["declare_liveliness_subscriber", "liveliness_query"],
     "flows": ["ingress"], "permission": "allow", "key_exprs": [f"{_ALIVE}/**"]},
    {"id": "alive-replies", "messages": ["reply"], "flows": ["egress"], "permission": "allow",
     "key_exprs": [f"{_ALIVE}/**"]},
    {"id": "declarations-out", "messages": list(DECLARATIONS), "flows": ["egress"],
     "permission": "allow", "key_exprs": [f"{PREFIX}/**"]},
]

USER_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
PASSWORD_RE = re.compile(r"[\x21-\x39\x3b-\x7e]{8,256}")     # printable, no ':' or blanks


@dataclass(frozen=True)
class User:
    name: str
    role: str
    replica: str = "*"
    password: str = ""

    def __post_init__(self):
        if not USER_RE.fullmatch(self.name):
            raise ValueError(f"user {self.name!r}: use 1-64 letters, digits, '_', '.' or '-'")
        if self.role not in ROLES:
            raise ValueError(f"user {self.name!r}: role {self.role!r} is not one of "
                             f"{', '.join(ROLES)}")
        if self.replica != "*" and not REPLICA_RE.fullmatch(self.replica):
            raise ValueError(f"user {self.name!r}: replica {self.replica!r} is no key chunk")
        if not PASSWORD_RE.fullmatch(self.password):
            raise ValueError(f"user {self.name!r}: password must be 8-256 printable characters "
                             "without ':' or blanks")


def _keys(keys: tuple[str, ...], replica: str) -> list[str]:
    return sorted({k.replace("{replica}", replica) for k in keys})


def access_control(users: list[User]) -> dict:
    """The router's `access_control` block: default deny, one subject and policy per user."""
    rules, subjects, policies = [], [], []
    for u in users:
        role = ROLES[u.role]
        own = []
        for flow, table in (("ingress", role.sends), ("egress", role.receives)):
            for kind, keys in sorted(table.items()):
                rid = f"{u.name}-{flow}-{kind}"
                rules.append({"id": rid, "messages": [kind], "flows": [flow],
                              "permission": "allow", "key_exprs": _keys(keys, u.replica)})
                own.append(rid)
        subjects.append({"id": f"user-{u.name}", "usernames": [u.name]})
        policies.append({"id": f"policy-{u.name}", "rules": own + [r["id"] for r in COMMON],
                         "subjects": [f"user-{u.name}"]})
    rules += COMMON
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def dictionary(users: list[User]) -> str:
    """The router's user/password file (`transport/auth/usrpwd/dictionary_file`)."""
    names = [u.name for u in users]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate user names in {names}")
    return "".join(f"{u.name}:{u.password}\n" for u in users)


def router_config(users: list[User], listen: list[str], dictionary_file: str) -> dict:
    """A whole router configuration (zenohd -c FILE, or zenoh.Config.from_json5)."""
    return {"mode": "router", "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"dictionary_file": str(dictionary_file)}}},
            "access_control": access_control(users)}


def write_bus_config(out: str | Path, users: list[User], listen: list[str],
                     dictionary_path: str | None = None, owner: int | None = None
                     ) -> dict[str, Path]:
    """The files a router and its services mount: router.json5, users.txt (the router's
    dictionary) and one `<user>.password` per user, all readable by the owner only.
    `dictionary_path`: where users.txt will be inside the router's container (default: here).
    `owner`: the uid to own the folder and files (the containers' user, 1000, that reads them
    from a read-only mount; needs root), else whoever writes them."""
    out = Path(out)
    try:
        out.mkdir(parents=True, mode=0o700)
    except FileExistsError:
        # never chmod a folder that was there (`--out /tmp` as root would lock everyone out)
        mode = out.stat().st_mode
        if not out.is_dir() or mode & 0o077:
            raise ValueError(f"{out}: exists and is not a folder only its owner can use "
                             f"(mode {mode & 0o7777:o}); give a new folder") from None
    files = {"dictionary": out / "users.txt", "router": out / "router.json5"}
    _private(files["dictionary"], dictionary(users))
    cfg = router_config(users, listen, dictionary_path or str(files["dictionary"].resolve()))
    _private(files["router"], json.dumps(cfg, indent=2) + "\n")
    for u in users:
        files[u.name] = out / f"{u.name}.password"
        _private(files[u.name], u.password + "\n")
    if owner is not None:
        try:
            for path in (out, *files.values()):
                os.chown(path, owner, -1)
        except PermissionError:
            raise ValueError(f"{out}: cannot give the files to uid {owner} (needs root)") from None
    return files


def _private(path: Path, text: str) -> None:
    path.touch(mode=0o600, exist_ok=True)
    path.chmod(0o600)
    path.write_text(text)
