"""The `l2s` command line. Each subcommand is a thin wrapper over a module function."""
from __future__ import annotations

import argparse
import json
import sys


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


def cmd_bench(args) -> int:
    if args.what == "planner":
        from services.planner import bench

        res = bench.main(args.json, args.reps, args.warmup)
        print(json.dumps(res["scenes"]["straight4"] if "straight4" in res["scenes"] else res,
                         indent=1))
        print(json.dumps(res["ratios"]))
        return 0
    raise CliError(f"unknown benchmark {args.what!r}")


def cmd_plan(args) -> int:
    from services.planner.planner import Planner
    from services.planner.plot import plot_cycle
    from services.planner.scenes import BENCH_GOAL, scene

    problem = scene(args.scene)
    goal = _goal(args.goal)
    if goal is None and args.setting.startswith("RL"):
        goal = list(BENCH_GOAL)
    planner = Planner()
    result = planner.plan(problem, args.setting, goal, keep_candidates=True)
    if args.png:
        plot_cycle(problem, result, planner.config.vehicle, args.png)
    print(json.dumps(result.stats.to_dict(), indent=1))
    return 0


def cmd_up(args) -> int:
    """The main job. Until the service stack lands it runs the planner demo."""
    import os

    os.makedirs(args.out, exist_ok=True)
    for setting in ("B800", "RL2"):
        png = os.path.join(args.out, f"plan_straight4_{setting}.png")
        cmd_plan(argparse.Namespace(scene="straight4", setting=setting, goal=None, png=png))
        print(f"wrote {png}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="l2s", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    b = sub.add_parser("bench", help="benchmarks with JSON output")
    b.add_argument("what", choices=["planner"])
    b.add_argument("--json", help="write the full result here")
    b.add_argument("--reps", type=int, default=200)
    b.add_argument("--warmup", type=int, default=20)
    b.set_defaults(func=cmd_bench)

    pl = sub.add_parser("plan", help="plan one cycle on a fixed scene and draw it")
    pl.add_argument("--scene", default="straight4")
    pl.add_argument("--setting", default="B800")
    pl.add_argument("--goal", help="d,s_dot,tau for RL settings (default: the bench goal)")
    pl.add_argument("--png", help="write a bird's-eye PNG here")
    pl.set_defaults(func=cmd_plan)

    up = sub.add_parser("up", help="the main job (planner demo for now)")
    up.add_argument("--out", default="artifacts")
    up.set_defaults(func=cmd_up)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (CliError, ValueError, FileNotFoundError) as exc:
        print(f"l2s {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
