"""Bird's-eye PNG of one planning cycle: road, obstacles, candidates by class, choice."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from l2s.core.boxes import box_corners  # noqa: E402
from l2s.core.outcomes import CANDIDATE_CLASSES  # noqa: E402
from l2s.core.setting import parse_setting  # noqa: E402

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


def scene_extent(problem, result, margin: float = 1.5) -> tuple[float, float, float, float]:
    """x0, x1, y0, y1 of what one cycle's picture shows: the candidates, the chosen
    trajectory, the ego and the obstacles near them, plus a margin (the road outside this
    window is left out, so a long straight road does not shrink the scene to a strip)."""
    tr = result.trajectory
    xs, ys = [np.asarray(tr["x"])], [np.asarray(tr["y"])]
    if result.candidate_xy is not None:
        xs.append(np.asarray(result.candidate_xy[0]).ravel())
        ys.append(np.asarray(result.candidate_xy[1]).ravel())
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
    car = 3.0                                   # a box's half length and then some
    x0, x1 = min(x0, tr["x"][0] - car), max(x1, tr["x"][0] + car)
    y0, y1 = min(y0, tr["y"][0] - car), max(y1, tr["y"][0] + car)
    poses = problem.obstacles.poses
    if poses.size:
        near = poses[:, 0, :2]
        keep = (near[:, 0] > x0 - 20) & (near[:, 0] < x1 + 20) & \
               (near[:, 1] > y0 - 20) & (near[:, 1] < y1 + 20)
        if keep.any():
            x0, x1 = min(x0, near[keep, 0].min() - car), max(x1, near[keep, 0].max() + car)
            y0, y1 = min(y0, near[keep, 1].min() - car), max(y1, near[keep, 1].max() + car)
    return x0 - margin, x1 + margin, y0 - margin, y1 + margin


def plot_cycle(problem, result, vehicle, png_path: str, title: str = "", ax=None) -> None:
    """One cycle drawn to scale, cropped to the scene (scene_extent), legend below the
    drawing. With `ax`, draws into it and leaves saving to the caller."""
    x0, x1, y0, y1 = scene_extent(problem, result)
    own = ax is None
    if own:
        width = 10.0                              # the axes; the legend adds ~2.5 in
        height = float(np.clip(width * (y1 - y0) / max(x1 - x0, 1.0), 1.8, 7.0))
        fig, ax = plt.subplots(figsize=(width + 2.5, height + 0.9))
    s0 = problem.ego.s
    draw_road(ax, problem.path, problem.road, (s0 - 15, s0 + 150))
    if result.candidate_xy is not None:
        xs, ys = result.candidate_xy
        # failed classes first, so the feasible ones lie on top
        order = [c for c in range(len(CANDIDATE_CLASSES)) if CANDIDATE_CLASSES[c] != "feasible"]
        order.append(CANDIDATE_CLASSES.index("feasible"))
        for cls_id in order:
            name = CANDIDATE_CLASSES[cls_id]
            idx = np.flatnonzero(result.classes == cls_id)
            if idx.size:
                ax.plot(xs[idx].T, ys[idx].T, color=CLASS_COLOURS[name], lw=0.6, alpha=0.55)
            ax.plot([], [], color=CLASS_COLOURS[name], lw=2, label=f"{name} ({idx.size})")
        if parse_setting(result.stats.setting).kind == "neighbourhood":   # row 0: the agent's goal
            ax.plot(xs[0], ys[0], color="#9b5de5", lw=2.0, ls="--", label="proposal")
    poses, dims = problem.obstacles.poses, problem.obstacles.dims
    for k in range(poses.shape[0]):
        for j in range(0, poses.shape[1], 10):
            draw_box(ax, *poses[k, j], *dims[k], fc="#457b9d", ec="k", lw=0.6,
                     alpha=0.9 if j == 0 else 0.2)
    ax.plot([], [], "s", color="#457b9d", label="obstacle (now, +1 s, +2 s, +3 s)")
    tr = result.trajectory
    ax.plot(tr["x"], tr["y"], color="#1d3557", lw=2.5, label="chosen")
    draw_box(ax, tr["x"][0], tr["y"][0], tr["psi"][0], vehicle.length, vehicle.width,
             fc="#e76f51", ec="k")
    ax.plot([], [], "s", color="#e76f51", label="ego")
    st = result.stats
    ax.set_title(title or f"{st.setting}: {st.candidates} candidates, "
                 f"{st.counts['feasible']} feasible, goal {np.round(st.chosen_goal, 2).tolist()}"
                 f", fallback {st.fallback}", fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    if own:
        fig.savefig(png_path, dpi=120, bbox_inches="tight", pad_inches=0.08)
        plt.close(fig)
