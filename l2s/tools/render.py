"""Draw a driven episode: a PNG (road, obstacle tracks, ego path coloured by speed) or a
GIF (one frame per 0.5 s)."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from l2s.core.boxes import box_corners  # noqa: E402


def _draw_static(ax, episode):
    sc = episode.scenario
    for lane in sc.lanes:
        poly = np.vstack([lane.right, lane.left[::-1]])
        ax.add_patch(Polygon(poly, closed=True, fc="#eeeeee", ec="#999999", lw=0.6, zorder=0))
    ref = sc.reference
    ax.plot(ref[:, 0], ref[:, 1], "k:", lw=0.7, label="Gamma")
    g = episode.goal
    s = np.linspace(g.s_lo, g.s_hi, 20)
    xs, ys = [], []
    for d in (g.d_lo, g.d_hi):
        x, y = episode.path.to_cartesian(s, np.full_like(s, d))
        xs.append(x)
        ys.append(y)
    ax.fill(np.concatenate([xs[0], xs[1][::-1]]), np.concatenate([ys[0], ys[1][::-1]]),
            color="#90be6d", alpha=0.4, label="goal")


def _box(ax, x, y, psi, length, width, **kw):
    c = box_corners(x, y, np.cos(psi), np.sin(psi), length / 2, width / 2)
    return ax.add_patch(Polygon(c, closed=True, **kw))


def _limits(ax, episode):
    log = episode.ego_log
    xs = np.array([r["x"] for r in log])
    ys = np.array([r["y"] for r in log])
    ref = episode.scenario.reference
    lo = np.minimum(ref.min(0), [xs.min(), ys.min()]) - 10
    hi = np.maximum(ref.max(0), [xs.max(), ys.max()]) + 10
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def render_png(episode, out: str, title: str = "") -> None:
    sc = episode.scenario
    fig, ax = plt.subplots(figsize=(12, 6))
    _draw_static(ax, episode)
    n = len(episode.ego_log)
    for k, ob in enumerate(sc.obstacles):
        for j in range(0, n, 10):
            pose, _, present = sc.obstacle_state(j)
            if present[k]:
                _box(ax, *pose[k], ob.length, ob.width, fc="#457b9d", ec="k", lw=0.4,
                     alpha=0.15 + 0.6 * (j == 0))
    log = episode.ego_log
    x, y, v = (np.array([r[key] for r in log]) for key in ("x", "y", "v"))
    sct = ax.scatter(x, y, c=v, s=6, cmap="viridis", zorder=3)
    fig.colorbar(sct, ax=ax, label="ego speed [m/s]")
    for j in range(0, n, 10):
        r = log[j]
        _box(ax, r["x"], r["y"], r["psi"], episode.vehicle.length, episode.vehicle.width,
             fc="none", ec="#e76f51", lw=0.6, zorder=4)
    ax.set_title(title or f"{sc.name} | {episode.config.setting} | {episode.outcome} "
                 f"after {episode.t:.1f} s")
    ax.set_aspect("equal")
    _limits(ax, episode)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def render_gif(episode, out: str, every: int = 5) -> None:
    sc = episode.scenario
    fig, ax = plt.subplots(figsize=(10, 5))
    _draw_static(ax, episode)
    ax.set_aspect("equal")
    _limits(ax, episode)
    patches: list = []
    log = episode.ego_log
    frames = list(range(0, len(log), every))

    def draw(j):
        for p in patches:
            p.remove()
        patches.clear()
        pose, _, present = sc.obstacle_state(j)
        for k, ob in enumerate(sc.obstacles):
            if present[k]:
                patches.append(_box(ax, *pose[k], ob.length, ob.width, fc="#457b9d", ec="k"))
        r = log[j]
        patches.append(_box(ax, r["x"], r["y"], r["psi"], episode.vehicle.length,
                            episode.vehicle.width, fc="#e76f51", ec="k"))
        ax.set_title(f"{sc.name} | {episode.config.setting} | t = {r['t']:.1f} s, "
                     f"v = {r['v']:.1f} m/s")
        return patches

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    anim.save(out, writer=PillowWriter(fps=10))
    plt.close(fig)
