"""`l2s report --from DIR --out DIR`: the paper's figures for l2s's own runs, and one HTML page
that puts them next to the paper's published numbers.

Reads the JSON files `l2s eval` writes (a generated suite per setting, or a folder of
CommonRoad files: the pool) and `l2s bench planner` writes; per-cycle runtimes come from each
eval's `<json>.episodes.jsonl` when it is there. Writes PNGs and `index.html` into the out
folder. Every number the page shows is taken from those files (each table cell names the file
and key it came from); the paper's numbers are the constants below, cited from its figures.
"""
from __future__ import annotations

import html
import json
import os
import platform
import sys
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from l2s.core.outcomes import CANDIDATE_CLASSES, EPISODE_OUTCOMES, ERROR  # noqa: E402
from l2s.tools.plot import CLASS_COLOURS  # noqa: E402

# ---- the paper's numbers (shared/reference: figures "Aggregate performance", "Distribution of
# trajectory outcomes", "Runtime per planning cycle"); 300 evasive test scenarios
PAPER_HARDWARE = "AMD Ryzen 9 7950X CPU, NVIDIA RTX 4090 GPU"
PAPER_SAMPLES = {"B800": 800, "B605": 605, "B236": 236, "B125": 125, "RL": 1, "RL1": 27,
                 "RL2": 125, "RL3": 343}
# percent of episodes; "feasibility" is the paper's failure by an empty feasible set (the
# uniform fallback counts as a failure there), so its success is l2s's strict success
PAPER_OUTCOMES = {
    "B800": {"success": 100.0, "collision": 0.0, "timelimit": 0.0, "feasibility": 0.0},
    "B125": {"success": 99.0, "collision": 0.666, "timelimit": 0.333, "feasibility": 0.0},
    "RL": {"success": 96.0, "collision": 2.0, "timelimit": 0.0, "feasibility": 2.0},
    "RL1": {"success": 98.0, "collision": 1.333, "timelimit": 0.0, "feasibility": 0.667},
    "RL2": {"success": 99.0, "collision": 1.0, "timelimit": 0.0, "feasibility": 0.0},
    "RL3": {"success": 100.0, "collision": 0.0, "timelimit": 0.0, "feasibility": 0.0},
}
# percent of all generated candidates; the uniform baselines are one bar ("Base") there
PAPER_SHARES = {
    "Base": {"feasible": 47.05, "obstacle": 3.82, "boundary": 31.29, "kinematic": 17.83},
    "RL": {"feasible": 95.91, "obstacle": 0.65, "boundary": 3.35, "kinematic": 0.10},
    "RL1": {"feasible": 93.44, "obstacle": 0.85, "boundary": 5.56, "kinematic": 0.15},
    "RL2": {"feasible": 88.74, "obstacle": 1.36, "boundary": 9.60, "kinematic": 0.30},
    "RL3": {"feasible": 82.93, "obstacle": 1.85, "boundary": 14.56, "kinematic": 0.66},
}
# ms per planning cycle (generation + evaluation; the world model's 3.75 ms not included)
PAPER_RUNTIME = {"B800": (9.45, 13.12), "B605": (9.1, 10.6), "B236": (6.2, 6.9),
                 "B125": (3.45, 4.03), "RL": (2.04, 2.06), "RL1": (2.30, 2.56),
                 "RL2": (3.41, 4.27), "RL3": (5.69, 7.60)}          # (median, mean)
PAPER_WORLD_MODEL_MS = 3.75
ORDER = ("B800", "B605", "B236", "B125", "B1", "random", "RL", "RL1", "RL2", "RL3")
OUTCOME_COLOURS = {"success": "#2a9d8f", "fallback": "#a8dadc", "collision": "#e63946",
                   "boundary": "#f4a261", "timelimit": "#e9c46a", "planner_failure": "#8d99ae",
                   "error": "#343a40"}


class ReportError(ValueError):
    """Nothing to report, or a file that is not what it claims (the message names it)."""


@dataclass
class Inputs:
    evals: dict[str, dict] = field(default_factory=dict)      # setting -> eval JSON (suites)
    pools: dict[str, dict] = field(default_factory=dict)      # setting -> eval JSON (folders)
    bench: dict | None = None
    files: dict[int, str] = field(default_factory=dict)       # id(obj) -> file name
    runtimes: dict[int, np.ndarray] = field(default_factory=dict)   # id(obj) -> per-cycle ms
    skipped: list[str] = field(default_factory=list)

    def name(self, obj: dict) -> str:
        return self.files[id(obj)]


def _setting_key(name: str) -> tuple:
    return (ORDER.index(name), "") if name in ORDER else (len(ORDER), name)


def per_cycle_runtimes(json_path: str, key: str) -> np.ndarray | None:
    """Every cycle's planner time (ms) of one eval, from its resumable episode log."""
    path = f"{json_path}.episodes.jsonl"
    if not os.path.exists(path):
        return None
    out = []
    with open(path) as fh:
        for line in fh:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if row.get("key") == key:
                out.extend(row["summary"].get("runtime_ms") or [])
    return np.asarray(out, float) if out else None


def load_inputs(folder: str) -> Inputs:
    """Sort the folder's JSON files into suite evals, pool evals and the planner bench."""
    if not os.path.isdir(folder):
        raise ReportError(f"--from: {folder} is not a folder")
    inp = Inputs()
    for name in sorted(os.listdir(folder)):
        if not name.endswith(".json"):
            continue
        path = os.path.join(folder, name)
        try:
            with open(path) as fh:
                doc = json.load(fh)
        except (OSError, json.JSONDecodeError) as exc:
            raise ReportError(f"--from: {name}: not readable JSON ({exc})") from None
        if isinstance(doc, dict) and "scenes" in doc and "ratios" in doc:
            inp.bench = doc
        elif isinstance(doc, dict) and {"setting", "episodes", "success_rate", "run"} <= set(doc):
            source = str(doc["run"].get("source", ""))
            target = inp.pools if source.startswith(("dir:", "file:")) or "commonroad" in doc \
                else inp.evals
            if doc["setting"] in target:
                inp.skipped.append(f"{name} (a second {doc['setting']} eval; "
                                   f"{inp.name(target[doc['setting']])} is used)")
                continue
            target[doc["setting"]] = doc
            rt = per_cycle_runtimes(path, doc["run"].get("key", ""))
            if rt is not None:
                inp.runtimes[id(doc)] = rt
        else:
            inp.skipped.append(f"{name} (neither an eval nor a planner bench)")
            continue
        inp.files[id(doc)] = name
    if not (inp.evals or inp.pools or inp.bench):
        raise ReportError(f"--from: {folder} holds no l2s eval or bench JSON file")
    inp.evals = dict(sorted(inp.evals.items(), key=lambda kv: _setting_key(kv[0])))
    inp.pools = dict(sorted(inp.pools.items(), key=lambda kv: _setting_key(kv[0])))
    return inp


# ----------------------------------------------------------------------------- figures
def _save(fig, out: str, name: str) -> str:
    fig.savefig(os.path.join(out, name), dpi=110, bbox_inches="tight", pad_inches=0.08)
    plt.close(fig)
    return name


def outcome_parts(row: dict, strict: bool) -> dict[str, float]:
    """Percent of episodes per outcome; strict splits the successes that needed the uniform
    fallback off as their own (failed) part, as the paper counts them."""
    parts = {"success": 100 * row["success_rate_no_fallback" if strict else "success_rate"]}
    if strict:
        parts["fallback"] = 100 * (row["success_rate"] - row["success_rate_no_fallback"])
    for o in EPISODE_OUTCOMES[1:] + (ERROR,):
        parts[o] = 100 * row.get(f"{o}_rate", 0.0)
    return parts


def fig_success(evals: dict[str, dict], out: str) -> str:
    settings = list(evals)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for ax, strict in zip(axes, (False, True)):
        bottom = np.zeros(len(settings))
        parts = [outcome_parts(evals[s], strict) for s in settings]
        for key in parts[0]:
            vals = np.array([p[key] for p in parts])
            if vals.any() or key == "success":
                ax.bar(settings, vals, bottom=bottom, color=OUTCOME_COLOURS[key],
                       edgecolor="k", lw=0.4, label=key.replace("_", " ") +
                       (" (needed the uniform fallback)" if key == "fallback" else ""))
            bottom += vals
        paper = [PAPER_OUTCOMES.get(s, {}).get("success") for s in settings]
        xs = [i for i, p in enumerate(paper) if p is not None]
        if xs:
            ax.plot(xs, [paper[i] for i in xs], "kx", ms=8, mew=2, label="paper's success")
        low = min(80.0, float(min(outcome_parts(evals[s], strict)["success"] for s in settings)) - 5)
        ax.set_ylim(max(low, 0.0), 100.5)
        ax.set_title("strict success (fallback = failure, the paper's)" if strict
                     else "success (l2s: fails only if even the fallback fails)", fontsize=10)
        ax.set_xlabel("setting")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("episodes [%]")
    handles, labels = {}, {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(handles.values(), handles.keys(), loc="upper center", ncol=4, fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.0))
    return _save(fig, out, "success.png")


def fig_feasible_share(evals: dict[str, dict], out: str) -> str:
    settings = list(evals)
    order = ["feasible", "obstacle", "boundary", "kinematic", "invalid"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(settings) + 2), 3.6))
    x = np.arange(len(settings))
    w = 0.38
    for offset, source in ((-w / 2, "l2s"), (w / 2, "paper")):
        bottom = np.zeros(len(settings))
        for cls in order:
            if source == "l2s":
                vals = np.array([100 * evals[s]["outcome_shares"][cls] for s in settings])
            else:
                vals = np.array([PAPER_SHARES.get(paper_share_key(s), {}).get(cls, 0.0)
                                 for s in settings])
            ax.bar(x + offset, vals, w, bottom=bottom, color=CLASS_COLOURS[cls], edgecolor="k",
                   lw=0.4, hatch="//" if source == "paper" else None,
                   label=cls if source == "l2s" else None)
            bottom += vals
    ax.set_xticks(x, [f"{s}\nl2s | paper" for s in settings], fontsize=8)
    ax.set_ylabel("candidates [%]")
    ax.set_ylim(0, 100)
    ax.set_title("Candidates by outcome class (left: l2s, right, hatched: the paper; "
                 "the paper's uniform bar is one for all uniform settings)", fontsize=9)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return _save(fig, out, "feasible_share.png")


def paper_share_key(setting: str) -> str:
    return "Base" if setting.startswith("B") else setting


def fig_runtime(inp: Inputs, out: str) -> str:
    evals = inp.evals
    settings = list(evals)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 3.8))
    data, stats = [], []
    for s in settings:
        rt = inp.runtimes.get(id(evals[s]))
        data.append(rt if rt is not None else np.array([]))
        stats.append(evals[s]["runtime_ms"])
    y = np.arange(len(settings))[::-1]
    if all(d.size for d in data):
        ax.boxplot(data, positions=y, orientation="horizontal", widths=0.6, showfliers=False,
                   medianprops={"color": "k"}, patch_artist=True,
                   boxprops={"facecolor": "#a8dadc"})
    else:        # no episode logs beside the JSON: median and p95 from the table
        med = [st["median"] or 0.0 for st in stats]
        p95 = [st["p95"] or 0.0 for st in stats]
        ax.barh(y, med, color="#a8dadc", edgecolor="k", lw=0.4, label="median")
        ax.errorbar(med, y, xerr=[np.zeros(len(med)), np.subtract(p95, med)], fmt="none",
                    ecolor="k", capsize=3, label="to p95")
    pm = [PAPER_RUNTIME.get(s, (None, None))[1] for s in settings]
    py = [yy for yy, v in zip(y, pm) if v is not None]
    if py:
        ax.plot([v for v in pm if v is not None], py, "kx", ms=8, mew=2, label="paper's mean")
    ax.plot([v["mean"] for v in stats], y, "o", color="#e76f51", ms=5, label="l2s mean")
    ax.set_yticks(y, settings)
    ax.set_xlabel("planner time per cycle [ms]")
    ax.set_title("Runtime per planning cycle (boxes: l2s, whiskers 5-95 %)" if all(
        d.size for d in data) else "Runtime per planning cycle (l2s median, p95)", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    # against samples per cycle: the evals, the planner bench, the paper
    bx.plot([evals[s]["samples_per_cycle"] for s in settings],
            [evals[s]["runtime_ms"]["median"] for s in settings], "o", color="#2a9d8f",
            label="l2s eval (median)")
    for s in settings:
        bx.annotate(s, (evals[s]["samples_per_cycle"], evals[s]["runtime_ms"]["median"]),
                    fontsize=7, xytext=(3, 3), textcoords="offset points")
    if inp.bench:
        for scene, rows in inp.bench["scenes"].items():
            pts = sorted((r["candidates"], r["median_ms"]) for r in rows.values())
            bx.plot(*zip(*pts), "s", ms=4, alpha=0.7, label=f"l2s bench {scene} (median)")
    bx.plot([PAPER_SAMPLES[s] for s in PAPER_RUNTIME], [v[0] for v in PAPER_RUNTIME.values()],
            "kx", ms=7, mew=2, label="paper (median)")
    bx.set_xscale("log")
    bx.set_xlabel("samples per cycle")
    bx.set_ylabel("planner time per cycle [ms]")
    bx.set_title("Runtime against samples per cycle", fontsize=10)
    bx.grid(alpha=0.3)
    bx.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return _save(fig, out, "runtime.png")


def suite_of(doc: dict) -> tuple[str, int, int] | None:
    """(suite, n, seed) of an eval over a generated suite (run.source `suite:NAME:N:SEED`)."""
    parts = str(doc["run"].get("source", "")).split(":")
    if len(parts) == 4 and parts[0] == "suite":
        try:
            return parts[1], int(parts[2]), int(parts[3])
        except ValueError:
            return None
    return None


LEAD_CYCLES = 15      # the picture: this many cycles (1.5 s) before the closest approach


def evasive_cycle(setting: str, scenario, proposer=None):
    """Drive one scenario with a setting and keep the cycle LEAD_CYCLES before the ego comes
    closest to an obstacle: the candidates bend around it there (problem, result, cycle,
    vehicle)."""
    from collections import deque

    from l2s.core.setting import needs_goal
    from l2s.sim.episode import Episode, EpisodeConfig
    from l2s.sim.evaluate import suite_rng

    config = EpisodeConfig(setting)
    ep = Episode(scenario, config, rng=suite_rng(config, 0))
    wants = needs_goal(setting)
    if proposer is not None:
        proposer.reset()
    recent: deque = deque(maxlen=LEAD_CYCLES + 1)
    best, best_d, first, reward, cycle = None, np.inf, True, 0.0, 0
    while not ep.done:
        goal = proposer(ep.observation(), reward, first) if wants else None
        problem = ep.problem()
        result = ep.planner.plan(problem, setting, goal, ep.rng, keep_candidates=True)
        recent.append((problem, result, cycle))
        tr = result.trajectory
        near = problem.obstacles.poses[:, 0, :2]
        d = float(np.hypot(near[:, 0] - tr["x"][0], near[:, 1] - tr["y"][0]).min()) \
            if near.size else np.inf
        if best is None or d < best_d:
            best, best_d = recent[0], d
        reward, _, _, _ = ep.apply(result)
        first, cycle = False, cycle + 1
    return best[0], best[1], best[2], ep.planner.config.vehicle


def fig_candidates(evals: dict[str, dict], out: str, checkpoint: str | None,
                   notes: list[str]) -> dict[str, str]:
    """One picture per setting of the first scenario of its suite, at its evasive cycle."""
    from l2s.core.setting import needs_goal
    from l2s.sim.generator import generate_scenario
    from l2s.tools.plot import plot_cycle

    proposer, pictures = None, {}
    for setting, doc in evals.items():
        spec = suite_of(doc)
        if spec is None:
            notes.append(f"{setting}: no candidate picture (the eval is not over a generated suite)")
            continue
        if needs_goal(setting) and proposer is None:
            try:
                from l2s.world_model.inference import load_proposer
                proposer = load_proposer(checkpoint)
            except Exception as exc:
                notes.append(f"{setting}: no candidate picture (checkpoint {checkpoint}: "
                             f"{type(exc).__name__}: {exc})")
                continue
        scenario = generate_scenario(spec[0], spec[2], 0)
        problem, result, cycle, vehicle = evasive_cycle(
            setting, scenario, proposer if needs_goal(setting) else None)
        name = f"candidates_{setting}.png"
        st = result.stats
        plot_cycle(problem, result, vehicle, os.path.join(out, name),
                   title=f"{setting} on {scenario.name}, cycle {cycle} ({LEAD_CYCLES} cycles "
                         f"before the closest pass): "
                         f"{st.candidates} candidates, {st.counts['feasible']} feasible, "
                         f"fallback {st.fallback}")
        pictures[setting] = name
    return pictures


def map_of(scenario: str) -> str:
    """A CommonRoad scenario id's map (DEU_Gar-1_2_T-1 -> DEU_Gar)."""
    return scenario.split("-")[0]


def fig_pool(setting: str, doc: dict, runtimes: np.ndarray | None, out: str) -> list[str]:
    from l2s.sim.metrics import cr_success

    rows = doc["episodes_detail"]
    driven = [d for d in rows if d["outcome"] != "refused"]
    maps: dict[str, list[int]] = {}
    for d in rows:
        ok = d["outcome"] != "refused" and (cr_success(d) if "cr_goal_reached" in d
                                            else d["outcome"] == "success")
        maps.setdefault(map_of(str(d["scenario"])), [0, 0, 0])
        maps[map_of(str(d["scenario"]))][0 if ok else (2 if d["outcome"] == "refused" else 1)] += 1
    names = sorted(maps)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(names) + 2), 3.4))
    bottom = np.zeros(len(names))
    for k, (label, colour) in enumerate((("success (CommonRoad's judge)", "#2a9d8f"),
                                         ("not solved", "#e63946"), ("refused", "#adb5bd"))):
        vals = np.array([maps[n][k] for n in names])
        ax.bar(names, vals, bottom=bottom, color=colour, edgecolor="k", lw=0.4, label=label)
        bottom += vals
    ax.set_ylabel("files")
    ax.set_xlabel("map")
    ax.tick_params(axis="x", rotation=60, labelsize=7)
    ax.set_title(f"{setting} on the CommonRoad pool: success by map", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    a = _save(fig, out, f"pool_{setting}_maps.png")

    causes = failure_causes(doc)
    fig, ax = plt.subplots(figsize=(7, 0.35 * max(len(causes), 1) + 1.2))
    labels = list(causes)[::-1]
    ax.barh(labels, [causes[k] for k in labels], color="#e76f51", edgecolor="k", lw=0.4)
    ax.set_xlabel("files")
    ax.set_title(f"{setting} on the CommonRoad pool: why files were not solved", fontsize=10)
    ax.tick_params(axis="y", labelsize=7)
    b = _save(fig, out, f"pool_{setting}_failures.png")

    fig, ax = plt.subplots(figsize=(7, 3))
    if runtimes is not None and runtimes.size:
        ax.hist(runtimes, bins=60, color="#a8dadc", edgecolor="k", lw=0.3)
        ax.axvline(float(np.median(runtimes)), color="k", lw=1, label="median")
        ax.set_xlabel("planner time per cycle [ms]")
        ax.set_ylabel("cycles")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
        ax.set_title(f"{setting} on the CommonRoad pool: runtime per cycle "
                     f"({runtimes.size} cycles of {len(driven)} files)", fontsize=10)
    else:
        st = doc["runtime_ms"]
        ax.barh(["median", "mean", "p95"], [st["median"] or 0, st["mean"] or 0, st["p95"] or 0],
                color="#a8dadc", edgecolor="k")
        ax.set_xlabel("planner time per cycle [ms]")
        ax.set_title(f"{setting}: runtime per cycle (no episode log beside the JSON)", fontsize=10)
    c = _save(fig, out, f"pool_{setting}_runtime.png")
    return [a, b, c]


def failure_causes(doc: dict) -> dict[str, int]:
    """Files not solved, by cause: l2s's outcome for the driven ones (with CommonRoad's
    collision / off-road verdict), the refusal reason for the rest."""
    from l2s.sim.metrics import cr_success

    causes: dict[str, int] = {}
    for d in doc["episodes_detail"]:
        if d["outcome"] == "refused":
            key = "refused: " + str(d.get("refusal") or d.get("reason") or "?")[:60]
        elif "cr_goal_reached" in d:
            if cr_success(d):
                continue
            key = ("CommonRoad: collision" if d.get("cr_collision") else
                   "CommonRoad: off road" if d.get("cr_offroad") else
                   f"goal not reached ({d['outcome']})")
        elif d["outcome"] == "success":
            continue
        else:
            key = d["outcome"]
        causes[key] = causes.get(key, 0) + 1
    return dict(sorted(causes.items(), key=lambda kv: -kv[1]))


# -------------------------------------------------------------------------------- HTML
def _get(doc: dict, key: str):
    for part in key.split("."):
        doc = doc[part]
    return doc


def cell(inp: Inputs, doc: dict, key: str, kind: str = "pct", optional: bool = False) -> str:
    """A table cell with a value from an input file, naming the file and key it came from
    (`optional`: a key older files lack gets an empty cell that names nothing)."""
    if optional:
        try:
            _get(doc, key)
        except (KeyError, TypeError):
            return "<td>&ndash;</td>"
    value = _get(doc, key)
    text = fmt(value, kind)
    return (f'<td data-src="{html.escape(inp.name(doc))}" data-key="{html.escape(key)}" '
            f'data-value="{html.escape(json.dumps(value))}" data-kind="{kind}">{text}</td>')


def fmt(value, kind: str) -> str:
    if value is None:
        return "&ndash;"
    if kind == "pct":
        return f"{100 * value:.1f} %"
    if kind == "ms":
        return f"{value:.3f}"
    if kind == "num":
        return f"{value:.1f}"
    if kind == "load":               # the 1-minute load average, of a [1, 5, 15] list
        return "&ndash;" if not value else f"{value[0]:.1f}"
    return html.escape(str(value))


def paper(value, kind: str = "pct100") -> str:
    if value is None:
        return '<td class="paper">&ndash;</td>'
    text = f"{value:.1f} %" if kind == "pct100" else f"{value:.2f}"
    return f'<td class="paper">{text}</td>'


def our_machine(inp: Inputs) -> str:
    docs = list(inp.evals.values()) + list(inp.pools.values())
    plat = docs[0]["run"].get("platform") if docs else None
    cpus = inp.bench["run"].get("cpus") if inp.bench else None
    if inp.bench:
        plat = plat or inp.bench["run"].get("platform")
    bits = [f"platform {plat}" if plat else "platform not recorded"]
    bits.append(f"{cpus} CPU cores (from the planner bench)" if cpus else
                f"{os.cpu_count()} CPU cores on the machine that made this report")
    return ", ".join(bits) + ", no GPU used by the planner"


def build_html(inp: Inputs, figures: dict, pictures: dict, pool_figs: dict, notes: list) -> str:
    e = inp.evals
    h = ["<!doctype html><html lang=en><head><meta charset=utf-8><title>l2s report</title>",
         "<style>body{font:14px/1.45 system-ui,sans-serif;margin:16px 24px;max-width:1200px}"
         "table{border-collapse:collapse;margin:8px 0 16px}th,td{border-bottom:1px solid #ddd;"
         "padding:3px 8px;text-align:right}th:first-child,td:first-child{text-align:left}"
         "td.paper{color:#555;background:#f4f4f4}img{max-width:100%;border:1px solid #eee}"
         ".muted{color:#666}</style></head><body>",
         "<h1>l2s report: the paper's figures for l2s's runs</h1>",
         f"<p class=muted>l2s: {html.escape(our_machine(inp))}. The paper: {PAPER_HARDWARE}; "
         "300 evasive test scenarios (CommonRoad). Grey cells are the paper's published numbers, "
         "read off its figures; every other number comes from the named input file.</p>"]
    if e:
        h.append("<h2>Success and failure per setting</h2>")
        h.append(f'<img src="{figures["success"]}" alt="success per setting">')
        h.append("<table id=success><tr><th>setting</th><th>file</th><th>episodes</th>"
                 "<th>success</th><th>strict success</th><th>paper success</th>"
                 "<th>collision</th><th>paper collision</th><th>boundary</th>"
                 "<th>time limit</th><th>paper time limit</th><th>planner failure</th>"
                 "<th>paper feasibility failure</th><th>error</th><th>fallback cycles</th></tr>")
        for s, doc in e.items():
            p = PAPER_OUTCOMES.get(s, {})
            h.append(f"<tr data-setting={s}><td>{s}</td><td>{html.escape(inp.name(doc))}</td>"
                     + cell(inp, doc, "episodes", "int") + cell(inp, doc, "success_rate")
                     + cell(inp, doc, "success_rate_no_fallback") + paper(p.get("success"))
                     + cell(inp, doc, "collision_rate") + paper(p.get("collision"))
                     + cell(inp, doc, "boundary_rate") + cell(inp, doc, "timelimit_rate")
                     + paper(p.get("timelimit")) + cell(inp, doc, "planner_failure_rate")
                     + paper(p.get("feasibility")) + cell(inp, doc, "error_rate")
                     + cell(inp, doc, "fallback_cycle_rate") + "</tr>")
        h.append("</table>")
        h.append("<h2>Feasible share by outcome class</h2>")
        h.append(f'<img src="{figures["feasible_share"]}" alt="candidates by class">')
        h.append("<table id=shares><tr><th>setting</th><th>samples / cycle</th>"
                 "<th>paper samples</th>" + "".join(
                     f"<th>{c}</th><th>paper {c}</th>" for c in CANDIDATE_CLASSES) + "</tr>")
        for s, doc in e.items():
            ps = PAPER_SHARES.get(paper_share_key(s), {})
            h.append(f"<tr data-setting={s}><td>{s}</td>" + cell(inp, doc, "samples_per_cycle",
                                                                   "num")
                     + paper(PAPER_SAMPLES.get(s), "num") + "".join(
                         cell(inp, doc, f"outcome_shares.{c}") + paper(ps.get(c))
                         for c in CANDIDATE_CLASSES) + "</tr>")
        h.append("</table>")
        h.append("<h2>Runtime per planning cycle</h2>")
        h.append(f'<img src="{figures["runtime"]}" alt="runtime per cycle">')
        h.append("<table id=runtime><tr><th>setting</th><th>median [ms]</th><th>mean [ms]</th>"
                 "<th>p95 [ms]</th><th>paper median [ms]</th><th>paper mean [ms]</th>"
                 "<th>load avg at start</th><th>at end</th></tr>")
        for s, doc in e.items():
            pm = PAPER_RUNTIME.get(s, (None, None))
            h.append(f"<tr data-setting={s}><td>{s}</td>" + cell(inp, doc, "runtime_ms.median",
                                                                   "ms")
                     + cell(inp, doc, "runtime_ms.mean", "ms") + cell(inp, doc, "runtime_ms.p95",
                                                                      "ms")
                     + paper(pm[0], "ms") + paper(pm[1], "ms")
                     + cell(inp, doc, "run.loadavg_start", "load", optional=True)
                     + cell(inp, doc, "run.loadavg_end", "load", optional=True) + "</tr>")
        h.append(f"</table><p class=muted>The paper's world model adds {PAPER_WORLD_MODEL_MS} ms "
                 "per cycle, not in these times (nor is l2s's). The load averages (1 minute, "
                 "as `l2s eval` recorded them; &ndash;: not recorded) say whether a time is an "
                 "idle figure: on a machine with other work, compare settings within one "
                 "eval, or use the planner bench below.</p>")
    if inp.bench:
        h.append("<h2>Planner bench (fixed scenes)</h2><table id=bench><tr><th>scene</th>"
                 "<th>setting</th><th>candidates</th><th>feasible</th><th>median [ms]</th>"
                 "<th>p95 [ms]</th></tr>")
        for scene, rows in inp.bench["scenes"].items():
            for s, r in rows.items():
                h.append(f"<tr><td>{scene}</td><td>{s}</td>"
                         + cell(inp, inp.bench, f"scenes.{scene}.{s}.candidates", "int")
                         + cell(inp, inp.bench, f"scenes.{scene}.{s}.feasible", "int")
                         + cell(inp, inp.bench, f"scenes.{scene}.{s}.median_ms", "ms")
                         + cell(inp, inp.bench, f"scenes.{scene}.{s}.p95_ms", "ms") + "</tr>")
        h.append("</table>")
    if pictures:
        h.append("<h2>Candidate sets, one scenario per setting</h2>")
        for s, name in pictures.items():
            h.append(f'<h3>{s}</h3><img src="{name}" alt="candidates of {s}">')
    for s, doc in inp.pools.items():
        cr = doc.get("commonroad", {})
        h.append(f"<h2>CommonRoad pool: {s} ({html.escape(inp.name(doc))})</h2>")
        h.append("<table id=pool-" + s + "><tr><th>files</th><th>imported</th><th>refused</th>"
                 "<th>CommonRoad success</th><th>strict</th><th>collisions</th><th>off road</th>"
                 "<th>valid solutions</th><th>median [ms]</th></tr><tr>")
        for key, kind in (("files", "int"), ("imported", "int"), ("refused", "int"),
                          ("cr_success_rate", "pct"), ("cr_success_rate_no_fallback", "pct"),
                          ("cr_collisions", "int"), ("cr_offroad", "int"),
                          ("solutions_valid", "int")):
            h.append(cell(inp, doc, f"commonroad.{key}", kind) if key in cr else "<td>&ndash;</td>")
        h.append(cell(inp, doc, "runtime_ms.median", "ms") + "</tr></table>")
        for name in pool_figs.get(s, []):
            h.append(f'<img src="{name}" alt="{name}">')
    if notes or inp.skipped:
        h.append("<h2>Left out</h2><ul>" + "".join(
            f"<li>{html.escape(n)}</li>" for n in notes + [f"skipped {s}" for s in inp.skipped])
            + "</ul>")
    h.append(f"<p class=muted>Made by <code>l2s report</code> (python {sys.version.split()[0]}, "
             f"{html.escape(platform.platform())}).</p></body></html>")
    return "\n".join(h)


def make_report(src: str, out: str, checkpoint: str | None = None,
                candidates: bool = True) -> dict:
    """Every figure the inputs allow and index.html; returns what was written."""
    inp = load_inputs(src)
    os.makedirs(out, exist_ok=True)
    figures, notes = {}, []
    if inp.evals:
        figures["success"] = fig_success(inp.evals, out)
        figures["feasible_share"] = fig_feasible_share(inp.evals, out)
        figures["runtime"] = fig_runtime(inp, out)
    pictures = fig_candidates(inp.evals, out, checkpoint, notes) if candidates else {}
    pool_figs = {s: fig_pool(s, doc, inp.runtimes.get(id(doc)), out)
                 for s, doc in inp.pools.items()}
    page = build_html(inp, figures, pictures, pool_figs, notes)
    with open(os.path.join(out, "index.html"), "w") as fh:
        fh.write(page)
    written = sorted(list(figures.values()) + list(pictures.values())
                     + [n for v in pool_figs.values() for n in v] + ["index.html"])
    return {"out": out, "files": written, "notes": notes, "skipped": inp.skipped}
