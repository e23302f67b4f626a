"""Bird's-eye PNG of one planning cycle: road, obstacles, candidates by class, choice."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from l2s.core.boxes import box_corners  # noqa: E402
from l2s.core.outcomes import CANDIDATE_CLASSES  # noqa: E402

CLASS_COLOURS = {"feasible": "#2a9d8f", "invalid": "#8d99ae", "kinematic": "#e9c46a",
                 "boundary": "#f4a261", "obstacle": "#e63946"}


def draw_road(ax, path, road, s_range=None):
    s = path.s if s_range is None else path.s[(path.s >= s_range[0]) & (path.s <= s_range[1])]
    left, right = road.at(path, s)
    for d, style in ((left, "-"), (right, "-"), (np.zeros_like(s), ":")):
        x, y = path.to_cartesian(s, d)
        ax.plot(x, y, "k" + style, lw=1.0 if style == "-" else 0.6, alpha=0.8)
    xl, yl = path.to_cartesian(s, left)
    xr, yr = path.to_cartesian(s, right)
    ax.fill(np.concatenate([xl, xr[::-1]]), np.concatenate([yl, yr[::-1]]),
            color="#eeeeee", zorder=0)


def draw_box(ax, x, y, psi, length, width, **kw):
    corners = box_corners(x, y, np.cos(psi), np.sin(psi), length / 2, width / 2)
    ax.add_patch(Polygon(corners, closed=True, **kw))


def plot_cycle(problem, result, vehicle, png_path: str, title: str = "") -> None:
    fig, ax = plt.subplots(figsize=(12, 5))
    s0 = problem.ego.s
    draw_road(ax, problem.path, problem.road, (s0 - 15, s0 + 80))
    if result.candidate_xy is not None:
        xs, ys = result.candidate_xy
        for cls_id, name in enumerate(CANDIDATE_CLASSES):
            idx = np.flatnonzero(result.classes == cls_id)
            for k in idx:
                ax.plot(xs[k], ys[k], color=CLASS_COLOURS[name], lw=0.5, alpha=0.5)
            ax.plot([], [], color=CLASS_COLOURS[name], label=f"{name} ({idx.size})")
    poses, dims = problem.obstacles.poses, problem.obstacles.dims
    for k in range(poses.shape[0]):
        for j in range(0, poses.shape[1], 10):
            draw_box(ax, *poses[k, j], *dims[k], fc="#457b9d", ec="k", alpha=0.9 if j == 0 else 0.2)
    tr = result.trajectory
    ax.plot(tr["x"], tr["y"], color="#1d3557", lw=2.5, label="chosen")
    draw_box(ax, tr["x"][0], tr["y"][0], tr["psi"][0], vehicle.length, vehicle.width,
             fc="#2a9d8f", ec="k")
    st = result.stats
    ax.set_title(title or f"{st.setting}: {st.candidates} candidates, "
                 f"{st.counts['feasible']} feasible, goal {np.round(st.chosen_goal, 2).tolist()}"
                 f", fallback {st.fallback}")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)
