"""The `l2s` command line. Each subcommand is a thin wrapper over a module function."""
from __future__ import annotations

import argparse
import json
import os
import sys

from l2s.core.action import AGENT_DOMAINS
from l2s.net.stack import StackError
from l2s.world_model.checkpoints import checkpoint_for


class CliError(Exception):
    """An error to report on stderr as one line (exit status 2), never a traceback."""


def _goal(text: str | None):
    if text is None:
        return None
    try:
        parts = [float(v) for v in text.split(",")]
    except ValueError:
        raise CliError(f"--goal: expected three numbers d,s_dot,tau, got {text!r}") from None
    if len(parts) != 3:
        raise CliError(f"--goal: expected three numbers d,s_dot,tau, got {text!r}")
    return parts


def _at_least(name: str, value, minimum) -> None:
    if value < minimum:
        raise CliError(f"{name} must be >= {minimum}, got {value}")


def planner_threads() -> None:
    """In-process planning and inference are serial unless $L2S_PLANNER_THREADS /
    $L2S_TORCH_THREADS ask for more (docs/planner.md, "Threads": a spinning pool loses to
    the serial path on a machine whose cores are taken). Called once a command has imported
    what it runs: numba's pool, started before torch is loaded, competed with torch's
    threads (the world-model bench's batch-64 latency tripled)."""
    from l2s.planner.buffers import set_planner_threads

    set_planner_threads()
    if "torch" in sys.modules:
        from l2s.world_model.device import set_torch_threads

        set_torch_threads()


def cmd_bench(args) -> int:
    for name, value, minimum in (("--reps", args.reps, 1), ("--warmup", args.warmup, 0),
                                 ("--steps", args.steps, 1), ("--n", args.n, 1)):
        _at_least(name, value, minimum)
    _at_least("--busy", args.busy, 0)
    if args.threads is not None:
        _at_least("--threads", args.threads, 1)
        os.environ["L2S_PLANNER_THREADS"] = os.environ["L2S_TORCH_THREADS"] = str(args.threads)
    if args.what == "world-model":
        from l2s.tools import bench_world_model as report

        planner_threads()
        report.main(args.json, checkpoint_for("synthetic", args.checkpoint),
                    args.n if args.n != 300 else 40, args.device,
                    busy=args.busy)
        return 0
    if args.what == "stack":
        from l2s.tools import bench_stack

        bench_stack.main(args.json, args.setting, args.n, args.checkpoint, busy=args.busy,
                         secure=args.secure, url=args.url)
        return 0
    if args.what == "soak":
        from l2s.tools import bench_soak

        _at_least("--concurrency", args.concurrency, 1)
        res = bench_soak.main(args.json, args.n if args.n != 300 else 1000, args.concurrency,
                              args.checkpoint)
        return 0 if res["ok"] else 1
    if args.what == "env":
        from l2s.tools import bench_env

        bench_env.main(args.json, args.setting, args.steps)
        return 0
    if args.what == "peers":
        return bench_peers(args)
    if args.what == "learning":
        return bench_learning(args)
    if args.what == "upload":
        from l2s.tools import bench_upload

        _at_least("--obstacles", args.obstacles, 0)
        bench_upload.main(args.json, args.obstacles)
        return 0
    if args.what == "planner":
        from l2s.tools import bench_planner as bench

        planner_threads()
        res = bench.main(args.json, args.reps, args.warmup, busy=args.busy)
        print(json.dumps(res["scenes"]["straight4"] if "straight4" in res["scenes"] else res,
                         indent=1))
        print(json.dumps(res["ratios"]))
        if args.busy:
            print(json.dumps({**res["busy"], "load_average": [res["load_average_before"],
                                                              res["load_average_after"]]}))
        return 0
    raise CliError(f"unknown benchmark {args.what!r}")


def _commonroad_files_args(args, what: str) -> None:
    """--scenario (required) and --limit of the benchmarks that drive CommonRoad files."""
    if not args.scenario:
        raise CliError(f"--scenario is required for bench {what}: a CommonRoad FILE.xml or a "
                       "folder of them")
    if args.limit is not None:
        _at_least("--limit", args.limit, 1)


def bench_peers(args) -> int:
    """`l2s bench peers`: l2s settings and a peer planner on the same CommonRoad files."""
    from l2s.tools import bench_peers as bench
    from l2s.tools.peers import PeerUnavailable

    _commonroad_files_args(args, "peers")
    try:
        res = bench.main(args.scenario, args.json, args.settings, args.peer, args.limit,
                         args.planning_problem, args.replan_steps, args.checkpoint)
    except PeerUnavailable as exc:
        raise CliError(f"--peer {args.peer}: {exc}") from None
    print(bench.format_table(res["table"]))
    print(json.dumps(res["ratios"]))
    return 0


def bench_learning(args) -> int:
    """`l2s bench learning`: per-cycle compute, success, cost and clearance of the learned
    and the uniform settings on the same CommonRoad files."""
    from l2s.tools import bench_learning as bench

    _commonroad_files_args(args, "learning")
    try:
        res = bench.main(args.scenario, args.json, args.settings, args.limit,
                         args.planning_problem, args.replan_steps, args.checkpoint)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(bench.format_table(res["learning"]))
    return 0


def cmd_plan(args) -> int:
    from l2s.core.setting import needs_goal
    from l2s.planner.planner import Planner
    from l2s.tools.plot import plot_cycle
    from l2s.planner.scenes import BENCH_GOAL, scene

    planner_threads()
    problem = scene(args.scene)
    goal = _goal(args.goal)
    if goal is None and needs_goal(args.setting):
        goal = list(BENCH_GOAL)
    planner = Planner()
    result = planner.plan(problem, args.setting, goal, keep_candidates=True)
    if args.png:
        plot_cycle(problem, result, planner.config.vehicle, args.png)
    print(json.dumps(result.stats.to_dict(), indent=1))
    return 0


def _digest(paths: list[str]) -> str:
    import hashlib

    h = hashlib.sha256()
    for path in paths:
        try:
            with open(path, "rb") as fh:
                h.update(os.path.basename(path).encode() + b"\0" + fh.read())
        except OSError as exc:
            raise CliError(f"--scenario: cannot read {path}: {exc.strerror}") from None
    return h.hexdigest()[:12]


def _split_side(files: list[str], side: str) -> list[str]:
    """One side of the folder's map-disjoint split (sim/pool_split.py)."""
    from l2s.sim.pool_split import split_files

    try:
        chosen = split_files(files)[side]
    except ValueError as exc:
        raise CliError(f"--split: {exc}") from None
    if not chosen:
        raise CliError(f"--split {side}: no file of the folder is on that side")
    return chosen


def cmd_pool_split(args) -> int:
    """`l2s pool-split`: the map-disjoint split of a folder (printed; --json writes it)."""
    from l2s.sim.pool_split import describe, xml_names

    if not os.path.isdir(args.scenario):
        raise CliError(f"--scenario: {args.scenario} is not a folder")
    try:
        record = describe(xml_names(args.scenario))
    except ValueError as exc:
        raise CliError(f"--scenario: {exc}") from None
    for side in ("train", "validation"):
        print(f"{side}: {len(record[side]['files'])} files on {len(record[side]['maps'])} maps: "
              + " ".join(record[side]["maps"]))
    if args.json:
        from l2s.core.results import write_json

        write_json(args.json, record)
    return 0


def scenario_factories(args):
    """(factories, source, total, keys) from --scenario FILE.xml|DIR|suite:seed:index or
    --suite/--n/--seed. A folder is a suite of its CommonRoad files (sorted by name; each
    row is keyed by the file name, so a resumed run skips the files it has)."""
    from l2s.sim.commonroad_io import load_commonroad
    from l2s.sim.generator import SUITE_ID, generate_scenario

    problem = getattr(args, "planning_problem", None)
    split = getattr(args, "split", None)
    if split and not (getattr(args, "scenario", None) and os.path.isdir(args.scenario)):
        raise CliError("--split: needs --scenario DIR (a folder of CommonRoad files to split)")
    if getattr(args, "scenario", None):
        spec = args.scenario
        if os.path.isdir(spec):
            from l2s.sim.pool_split import xml_names

            try:
                files = [os.path.join(spec, f) for f in xml_names(spec)]
            except ValueError as exc:
                raise CliError(f"--scenario: {exc}") from None
            if split:
                files = _split_side(files, split)
            facs = [(lambda f=f: load_commonroad(f, planning_problem=problem)) for f in files]
            source = (f"dir:{os.path.abspath(spec)}:{_digest(files)}:pp={problem}"
                      + (f":split={split}" if split else ""))
            return facs, source, len(files), [os.path.basename(f) for f in files]
        if spec.endswith(".xml"):
            return ([lambda: load_commonroad(spec, planning_problem=problem)],
                    f"file:{spec}:{_digest([spec])}:pp={problem}", 1, None)
        parts = spec.split(":")
        if len(parts) != 3 or parts[0] not in SUITE_ID:
            raise CliError(f"--scenario: expected FILE.xml or suite:seed:index, got {spec!r}")
        try:
            seed, index = int(parts[1]), int(parts[2])
        except ValueError:
            raise CliError(f"--scenario: seed and index must be integers, got {spec!r}") from None
        if seed < 0 or index < 0:
            raise CliError(f"--scenario: seed and index must be >= 0, got {spec!r}")
        return [lambda: generate_scenario(parts[0], seed, index)], f"gen:{spec}", 1, None
    if args.suite not in SUITE_ID:
        raise CliError(f"--suite: unknown suite {args.suite!r}; choose one of {', '.join(SUITE_ID)}")
    if not 1 <= args.n <= 100000:
        raise CliError(f"--n must be in [1, 100000], got {args.n}")
    _at_least("--seed", args.seed, 0)
    facs = [(lambda i=i: generate_scenario(args.suite, args.seed, i)) for i in range(args.n)]
    return facs, f"suite:{args.suite}:{args.n}:{args.seed}", args.n, None


def scenario_world(args) -> str:
    """"commonroad" for --scenario FILE.xml or a folder of them driven by CommonRoad's KS
    model (--tracking auto or ks: the runs an agent of the scene's domain plans), else
    "synthetic"."""
    spec = getattr(args, "scenario", None) or ""
    ks = getattr(args, "tracking", "auto") in ("auto", "ks")
    return "commonroad" if ks and (spec.endswith(".xml") or os.path.isdir(spec)) else "synthetic"


def resolve_checkpoint(args) -> str:
    """--checkpoint, else the shipped agent of the scenario's world (checkpoints/real for
    CommonRoad files, checkpoints/default for generated scenarios); set on `args`."""
    args.checkpoint = checkpoint_for(scenario_world(args), args.checkpoint)
    return args.checkpoint


def episode_config(args):
    from l2s.core.setting import parse_setting
    from l2s.sim.episode import EpisodeConfig
    from l2s.world_model.checkpoints import agent_domain_for

    parse_setting(args.setting)
    # an agent proposes in the domain it was trained in (its checkpoint says which)
    return EpisodeConfig(setting=args.setting, replan_steps=args.replan_steps,
                         tracking=args.tracking, hold_cycles=getattr(args, "hold_cycles", None),
                         agent_domain=agent_domain_for(args.setting, args.checkpoint)).validate()


def proposer_for(args):
    """The world model's goal proposer for RL settings (None for uniform settings)."""
    from l2s.core.setting import needs_goal

    if not needs_goal(args.setting):
        return None, ""
    from l2s.world_model.inference import load_proposer

    proposer = load_proposer(args.checkpoint, device=getattr(args, "device", None))
    # the id a run records (and resumes by): the checkpoint and how its first step is filtered
    return proposer, f"{proposer.checkpoint_id}+first-burn-in-{proposer.batch.first_burn_in}"


def cmd_eval(args) -> int:
    from l2s.sim.evaluate import evaluate

    factories, source, total, keys = scenario_factories(args)
    resolve_checkpoint(args)
    config = episode_config(args)
    if args.solutions and os.path.exists(args.solutions) and not os.path.isdir(args.solutions):
        raise CliError(f"--solutions: {args.solutions} exists and is not a directory")
    proposer, pid = proposer_for(args)
    planner_threads()
    res = evaluate(factories, config, source, args.json, proposer, pid,
                   progress=not args.quiet, total=total, keys=keys,
                   solutions_dir=args.solutions)
    brief = {k: v for k, v in res.items() if k not in ("episodes_detail", "run")}
    print(json.dumps(brief, indent=1))
    return 0


def cmd_render(args) -> int:
    from l2s.planner.planner import Planner
    from l2s.sim.evaluate import run_episode
    from l2s.tools.render import render_gif, render_png

    if not args.scenario:
        raise CliError("--scenario is required: FILE.xml or suite:seed:index")
    if os.path.isdir(args.scenario):
        raise CliError("--scenario: render draws one scenario; give a FILE.xml, not a folder")
    if not args.out.endswith((".gif", ".png")):
        raise CliError(f"--out must end in .png or .gif, got {args.out!r}")
    for flag, path in (("--out", args.out), ("--solution", args.solution)):
        folder = os.path.dirname(os.path.abspath(path)) if path else None
        if folder and not os.path.isdir(folder):      # before driving, not after
            raise CliError(f"{flag}: no directory {folder}")
    factories, _, _, _ = scenario_factories(args)
    resolve_checkpoint(args)
    config = episode_config(args)
    proposer, _ = proposer_for(args)
    planner_threads()
    ep = run_episode(factories[0](), config, Planner(config.planner), proposer)
    if args.out.endswith(".gif"):
        render_gif(ep, args.out)
    else:
        render_png(ep, args.out)
    if args.solution:
        from l2s.sim.commonroad_solution import export_solution

        export_solution(ep, args.solution)
        print(f"wrote {args.solution}")
    print(json.dumps({k: v for k, v in ep.summary().items() if k != "runtime_ms"}))
    print(f"wrote {args.out}")
    return 0


def cmd_scenarios(args) -> int:
    from l2s.sim.commonroad_io import export_commonroad
    from l2s.sim.generator import SUITE_ID, generate_scenario

    if args.suite not in SUITE_ID:
        raise CliError(f"--suite: unknown suite {args.suite!r}; choose one of {', '.join(SUITE_ID)}")
    if not 1 <= args.n <= 100000:
        raise CliError(f"--n must be in [1, 100000], got {args.n}")
    _at_least("--seed", args.seed, 0)
    os.makedirs(args.out, exist_ok=True)
    for i in range(args.n):
        sc = generate_scenario(args.suite, args.seed, i)
        export_commonroad(sc, os.path.join(args.out, f"{sc.name}.xml"))
    print(f"wrote {args.n} scenarios to {args.out}")
    return 0


def cmd_train(args) -> int:
    from l2s.world_model import train
    from l2s.world_model.config import ConfigError, WMConfig
    from l2s.world_model.train_data import RealTraffic, TrainDataError

    overrides = {}
    for item in args.set or []:
        key, _, value = item.partition("=")
        if not key or not value:
            raise CliError(f"--set: expected key=value, got {item!r}")
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            raise CliError(f"--set {key}: value must be a JSON number/bool, got {value!r}") from None
    try:
        base = train.init_config(args.init) if args.init else WMConfig()
        config = base.with_overrides(overrides)       # the config checks the values
    except ConfigError as exc:
        raise CliError(f"--set {exc}" if exc.field else f"--set: {exc}") from None
    except TrainDataError as exc:
        raise CliError(str(exc)) from None
    if args.minutes <= 0:
        raise CliError(f"--minutes must be positive, got {args.minutes}")
    real = None
    if args.commonroad:
        envs = args.real_envs if args.real_envs is not None else max(1, config.envs // 4)
        real = RealTraffic(args.commonroad, envs)
    elif args.real_envs is not None:
        raise CliError("--real-envs: needs --commonroad DIR (the real files to drive)")
    if args.agent_domain is not None and real is None:
        raise CliError("--agent-domain: needs --commonroad DIR (generated scenarios have only "
                       "the paper's domain)")
    try:       # the trainer validates `real` first, before it generates the synthetic pool
        train.main(args.minutes, args.out, args.device, args.seed, args.resume, config,
                   real, args.init, args.agent_domain or "scene")
    except TrainDataError as exc:
        raise CliError(str(exc)) from None
    return 0


def cmd_up(args) -> int:
    """The main job: the whole stack as local processes with an embedded SQLite database."""
    from l2s.net.stack import Stack, run_until_interrupted

    # no --checkpoint: the world model serves each run its world's shipped agent
    probe = checkpoint_for("synthetic", args.checkpoint)
    has_wm = os.path.exists(os.path.join(probe, "model.pt"))
    if not has_wm:
        print(f"note: no checkpoint at {probe}: starting without world_model "
              "(RL settings will fail clearly)", file=sys.stderr)
    stack = Stack(zenoh_port=args.zenoh_port, http_port=args.port, db_path=args.db,
                  log_dir=args.logs, simulators=args.simulators, planners=args.planners,
                  world_model=has_wm, checkpoint=args.checkpoint,
                  secure=args.secure,
                  # the stack hands children no ambient L2S_API_TOKEN: pass it on explicitly
                  api_token=os.environ.get("L2S_API_TOKEN") or None)
    if stack.api_token:
        print("writes need Authorization: Bearer $L2S_API_TOKEN", file=sys.stderr)
    return run_until_interrupted(stack)


def cmd_bus_config(args) -> int:
    """Write a secure bus's router config, its user table and one password file per role,
    for a router and services that run elsewhere (compose, Kubernetes: docs/security.md)."""
    import secrets

    from l2s.net import acl

    roles = args.roles.split(",")
    for role in roles:
        if role not in acl.ROLES:
            raise CliError(f"--roles: {role!r} is not one of {', '.join(acl.ROLES)}")
    users = [acl.User(role, role, "*", secrets.token_urlsafe(24)) for role in roles]
    try:
        files = acl.write_bus_config(args.out, users, args.listen.split(","),
                                     args.dictionary_path, owner=args.owner)
    except ValueError as exc:
        raise CliError(f"--out {exc}") from None
    print(f"wrote {', '.join(sorted(str(f) for f in files.values()))}")
    return 0


def cmd_demo(args) -> int:
    """Submit a short suite through the HTTP API of a running (or self-started) stack."""
    import time

    import httpx

    from l2s.net.stack import Stack

    own = None
    try:
        httpx.get(args.url + "/healthz", timeout=2.0)
    except httpx.HTTPError:
        from urllib.parse import urlsplit

        parts = urlsplit(args.url)
        if parts.hostname not in ("127.0.0.1", "localhost") or parts.port is None:
            raise CliError(f"--url: no stack answers at {args.url}, and one can only be started "
                           "here for http://127.0.0.1:PORT or http://localhost:PORT") from None
        print(f"no stack at {args.url}; starting one", file=sys.stderr)
        port = parts.port
        own = Stack(http_port=port, zenoh_port=7447 + port - 8000,
                    db_path="artifacts/demo.db", log_dir="artifacts/demo-logs").start()
        own.wait_ready(timeout=180.0)
    try:
        headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
        body = {"settings": args.settings.split(","), "suite": "test", "n": args.n, "seed": args.seed}
        r = httpx.post(args.url + "/suites", json=body, headers=headers, timeout=30.0)
        if r.status_code != 202:
            raise CliError(f"POST /suites answered {r.status_code}: {r.text}")
        suite_id = r.json()["suite_id"]
        print(f"suite {suite_id}: {r.json()['runs']} runs", file=sys.stderr)
        while True:
            st = httpx.get(f"{args.url}/suites/{suite_id}", timeout=30.0).json()
            print(f"  progress {st['progress']}", file=sys.stderr)
            if st["done"]:
                break
            time.sleep(2.0)
        cols = ("setting", "episodes", "success_rate", "collision_rate", "planner_failure_rate",
                "error_rate", "samples_per_cycle", "feasible_share")
        print(" | ".join(cols) + " | runtime median ms | min dist median m")
        for row in st["table"]:
            vals = [f"{row[c]:.3f}" if isinstance(row[c], float) else str(row[c]) for c in cols]
            print(" | ".join(vals) + f" | {row['runtime_ms']['median']} | "
                  f"{row['min_obstacle_distance_m']['median']}")
        return 0
    finally:
        if own is not None:
            own.stop()


def cmd_report(args) -> int:
    from l2s.tools.report import make_report

    planner_threads()
    res = make_report(args.src, args.out, checkpoint_for("synthetic", args.checkpoint),
                      candidates=not args.no_candidates)
    for note in res["notes"] + [f"skipped {s}" for s in res["skipped"]]:
        print(f"l2s report: {note}", file=sys.stderr)
    print(f"wrote {len(res['files'])} files to {args.out}: {', '.join(res['files'])}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="l2s", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("bench", help="benchmarks with JSON output")
    b.add_argument("what", choices=["planner", "env", "stack", "world-model", "peers", "soak",
                                    "upload", "learning"])
    b.add_argument("--json", help="write the full result here")
    b.add_argument("--reps", type=int, default=200, help="planner: repetitions per setting")
    b.add_argument("--warmup", type=int, default=20)
    b.add_argument("--setting", default="RL", help="env: the planner setting")
    b.add_argument("--steps", type=int, default=5000, help="env: timed steps")
    b.add_argument("--n", type=int, default=300,
                   help="stack: suite size; soak: runs (default 1000)")
    b.add_argument("--concurrency", type=int, default=8, help="soak: clients submitting runs")
    b.add_argument("--obstacles", type=int, default=4000,
                   help="upload: static obstacles added to the crowded document")
    b.add_argument("--checkpoint", default=None,
                   help="world-model checkpoint (default: checkpoints/real for peers and "
                        "learning, which drive CommonRoad files; checkpoints/default otherwise)")
    b.add_argument("--device", default=None, help="world-model: cpu or cuda")
    b.add_argument("--scenario", help="peers, learning: a CommonRoad FILE.xml or a folder of "
                   "them")
    b.add_argument("--settings", default=None, help="peers: l2s settings (default B800,RL2,"
                   "RLA); learning: default B800,B125,RL,RL2,RLA")
    b.add_argument("--peer", default="reactive", help="peers: the peer planner "
                   "(reactive: commonroad-reactive-planner; needs pip install -e '.[peers]')")
    b.add_argument("--limit", type=int, default=None,
                   help="peers, learning: the first N files by name")
    b.add_argument("--planning-problem", type=int, default=None, dest="planning_problem",
                   help="peers: CommonRoad planning problem id (default: each file's first)")
    b.add_argument("--replan-steps", type=int, default=1, dest="replan_steps",
                   help="peers: steps executed per planning cycle (both planners)")
    b.add_argument("--busy", type=int, default=0,
                   help="planner, world-model, stack: also measure with N busy processes "
                        "(started and killed by the bench), idle and busy side by side")
    b.add_argument("--secure", action="store_true",
                   help="stack: latency through the authenticated bus beside the open one")
    b.add_argument("--url", default=None,
                   help="stack: measure the stack already serving here (e.g. the compose "
                        "deployment, http://127.0.0.1:8000) instead of starting local processes")
    b.add_argument("--threads", type=int, default=None,
                   help="planner/torch threads of the measured process (default: "
                        "$L2S_PLANNER_THREADS / $L2S_TORCH_THREADS, else 1)")
    b.set_defaults(func=cmd_bench)

    def scenario_args(q, with_suite=True):
        q.add_argument("--setting", default="B800")
        q.add_argument("--scenario", help="FILE.xml (CommonRoad), a folder of them, or "
                                          "suite:seed:index")
        q.add_argument("--planning-problem", type=int, default=None, dest="planning_problem",
                       help="CommonRoad planning problem id (default: the file's first)")
        if with_suite:
            q.add_argument("--suite", default="test")
            q.add_argument("--n", type=int, default=300)
            q.add_argument("--seed", type=int, default=0)
        q.add_argument("--checkpoint", default=None,
                       help="world-model checkpoint for RL settings (default: the shipped "
                            "agent of the scenario's world: checkpoints/real for CommonRoad "
                            "files, checkpoints/default for generated scenarios)")
        q.add_argument("--device", default=None, help="cpu or cuda (default: cuda if present)")
        q.add_argument("--tracking", default="auto",
                       choices=["auto", "perfect", "single_track", "ks"],
                       help="auto: ks (CommonRoad's KS model) for CommonRoad files, "
                            "perfect for generated scenarios")
        q.add_argument("--replan-steps", type=int, default=1, dest="replan_steps")
        q.add_argument("--hold-cycles", type=int, default=None, dest="hold_cycles",
                       help="cycles in a row that may execute the rest of the last plan where "
                            "the planner finds none (default: 10 on CommonRoad files, 0 on "
                            "generated scenarios; docs/commonroad.md)")
        q.add_argument("--split", default=None, choices=["train", "validation"],
                       help="with --scenario DIR: one side of its map-disjoint split "
                            "(l2s pool-split)")

    ps = sub.add_parser("pool-split", help="the map-disjoint train/validation split of a "
                        "folder of CommonRoad benchmark files")
    ps.add_argument("--scenario", required=True, help="the folder")
    ps.add_argument("--json", default=None, help="also write the split here")
    ps.set_defaults(func=cmd_pool_split)

    ev = sub.add_parser("eval", help="closed-loop evaluation with the paper's metrics")
    scenario_args(ev)
    ev.add_argument("--json", help="write the result here (resumable)")
    ev.add_argument("--solutions", default=None,
                    help="folder for one CommonRoad solution file per successful run")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    ev.set_defaults(func=cmd_eval)

    rd = sub.add_parser("render", help="drive one scenario and draw it (PNG or GIF)")
    scenario_args(rd, with_suite=False)
    rd.add_argument("--out", required=True)
    rd.add_argument("--solution", help="also write a CommonRoad solution file")
    rd.set_defaults(func=cmd_render)

    sc = sub.add_parser("scenarios", help="scenario suites")
    sc.add_argument("action", choices=["export"])
    sc.add_argument("--suite", default="test")
    sc.add_argument("--n", type=int, default=300)
    sc.add_argument("--seed", type=int, default=0)
    sc.add_argument("--out", required=True)
    sc.set_defaults(func=cmd_scenarios)

    pl = sub.add_parser("plan", help="plan one cycle on a fixed scene and draw it")
    pl.add_argument("--scene", default="straight4")
    pl.add_argument("--setting", default="B800")
    pl.add_argument("--goal", help="d,s_dot,tau for RL settings (default: the bench goal)")
    pl.add_argument("--png", help="write a bird's-eye PNG here")
    pl.set_defaults(func=cmd_plan)

    tr = sub.add_parser("train", help="train the world model and agent (setting RL)")
    tr.add_argument("--minutes", type=float, required=True, help="total wall-clock budget")
    tr.add_argument("--out", required=True, help="checkpoint directory")
    tr.add_argument("--device", default=None, help="cpu or cuda (default: cuda if present)")
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--resume", action="store_true")
    tr.add_argument("--set", action="append", help="override a WMConfig field, key=value")
    tr.add_argument("--commonroad", default=None, help="also drive the train side of this "
                    "folder's map-disjoint split of CommonRoad files (l2s pool-split)")
    tr.add_argument("--real-envs", type=int, default=None, dest="real_envs",
                    help="environments that drive the real files (default: a quarter)")
    tr.add_argument("--init", default=None, help="start from this checkpoint's weights "
                    "(its world-model config; fresh optimisers and replay)")
    tr.add_argument("--agent-domain", choices=AGENT_DOMAINS, default=None,
                    dest="agent_domain", help="the action domain the agent proposes in on "
                    "the real files (default: scene; docs/world_model.md)")
    tr.set_defaults(func=cmd_train)

    up = sub.add_parser("up", help="the main job: the whole stack as local processes")
    up.add_argument("--port", type=int, default=8000, help="gateway HTTP port (127.0.0.1)")
    up.add_argument("--zenoh-port", type=int, default=7447, dest="zenoh_port")
    up.add_argument("--db", default="l2s.db", help="SQLite database path")
    up.add_argument("--logs", default="artifacts/logs", help="per-service log files")
    up.add_argument("--simulators", type=int, default=1)
    up.add_argument("--planners", type=int, default=1)
    up.add_argument("--checkpoint", default=None,
                    help="one world-model checkpoint for every run (default: each run's "
                         "world's shipped agent, checkpoints/real for CommonRoad files and "
                         "checkpoints/default for generated scenarios)")
    up.add_argument("--secure", action="store_true",
                    help="authenticated, access-controlled bus (docs/security.md)")
    up.set_defaults(func=cmd_up)

    bc = sub.add_parser("bus-config", help="router config, users and passwords of a secure bus")
    bc.add_argument("--out", required=True, help="folder for router.json5, users.txt and "
                    "<user>.password (created, owner-only)")
    bc.add_argument("--listen", default="tcp/0.0.0.0:7447", help="router endpoints, comma-separated")
    bc.add_argument("--roles", default="simulator,planner,world_model,gateway,tool",
                    help="one user per role, named after it (any replica)")
    bc.add_argument("--dictionary-path", default=None, dest="dictionary_path",
                    help="where users.txt is mounted in the router's container "
                    "(default: its path here)")
    bc.add_argument("--owner", type=int, default=None,
                    help="uid to own the files (the containers' user, 1000; needs root)")
    bc.set_defaults(func=cmd_bus_config)

    rp = sub.add_parser("report", help="the paper's figures and an HTML page from eval/bench JSON")
    rp.add_argument("--from", required=True, dest="src",
                    help="folder with the JSON files of l2s eval and l2s bench planner")
    rp.add_argument("--out", required=True, help="folder for the PNGs and index.html")
    rp.add_argument("--checkpoint", default=None,
                    help="world model for the RL settings' candidate pictures")
    rp.add_argument("--no-candidates", action="store_true", dest="no_candidates",
                    help="skip the candidate-set pictures (they drive one scenario per setting)")
    rp.set_defaults(func=cmd_report)

    dm = sub.add_parser("demo", help="run a short suite through the HTTP API and print the table")
    dm.add_argument("--url", default="http://127.0.0.1:8000")
    dm.add_argument("--settings", default="B125,RL2")
    dm.add_argument("--n", type=int, default=20)
    dm.add_argument("--seed", type=int, default=0)
    dm.add_argument("--token", default=None, help="bearer token if the gateway needs one")
    dm.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ValueError, FileNotFoundError, StackError) as exc:
        print(f"l2s {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
