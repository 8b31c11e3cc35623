"""The paper's behaviour figures (matplotlib, Agg; each written as PNG and SVG, readable in greyscale).

Every function takes per-condition data (a dict condition → values, in display order) and an output path stem
(``.../density`` → ``density.png`` + ``density.svg``) and returns the written paths. Greyscale readability:
sequential colour maps with monotone lightness, and every colour distinction doubled by line style, marker or
hatching (wall-following trajectories: solid blue; others: dashed red; obstacles: black with white hatching).
"""
from __future__ import annotations

import math
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.collections import PolyCollection
from matplotlib.colors import PowerNorm

from cellworld import geometry as geo
from cellworld.world import World

#: arena/obstacle colours as in cellworld.render (arena grey 210, occlusions dark)
ARENA_EDGE = "0.35"
WALL_BLUE = "#1f4fd1"
OTHER_RED = "#d1301f"
LINESTYLES = ["-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 1))]
MARKERS = ["o", "s", "^", "D", "v", "P"]
plt.rcParams.update({"svg.fonttype": "none", "font.size": 9, "axes.titlesize": 9})


def _save(fig, stem) -> list[pathlib.Path]:
    stem = pathlib.Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for ext in (".png", ".svg"):
        p = stem.with_suffix(ext)
        fig.savefig(p, dpi=130 if ext == ".png" else None, bbox_inches="tight")
        out.append(p)
    plt.close(fig)
    return out


def _grid(n: int, max_cols: int = 4, size: float = 3.0, aspect: float = 0.9):
    cols = min(n, max_cols)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size * cols, size * aspect * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    return fig, list(axes.flat[:n])


def draw_arena(ax, world: World, obstacles: bool = True) -> None:
    """Arena hexagon outline, occluded cells (black, white-hatched), start and goal marks; equal axes."""
    v = geo.arena_vertices().numpy()
    ax.fill(v[:, 0], v[:, 1], facecolor="none", edgecolor=ARENA_EDGE, linewidth=1.0, zorder=1)
    if obstacles:
        occ = geo.hexagon_vertices(world.centres[world.occluded].to(torch.float64)).numpy()
        pc = PolyCollection(occ, facecolors="black", edgecolors="black", linewidths=0.3, hatch="////", zorder=3)
        ax.add_collection(pc)
    ax.plot([1.0], [0.5], marker="*", color="black", markersize=7, zorder=6, linestyle="none")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(0.5 - geo.ARENA_APOTHEM - 0.02, 0.5 + geo.ARENA_APOTHEM + 0.02)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)


def density_figure(densities: dict[str, torch.Tensor], world: World, stem) -> list[pathlib.Path]:
    """Per-cell visitation density (share of time, %) of each condition on the hex grid with the obstacles; one
    colour scale for all panels (square-root norm so that rarely visited cells stay visible)."""
    names = list(densities)
    fig, axes = _grid(len(names))
    free = geo.hexagon_vertices(world.centres[world.free_ids].to(torch.float64)).numpy()
    vmax = max(float(d.max()) * 100 for d in densities.values()) or 1.0
    norm = PowerNorm(0.5, vmin=0.0, vmax=vmax)
    mappable = None
    for ax, name in zip(axes, names):
        d = densities[name].double().numpy() * 100
        pc = PolyCollection(free, array=d, cmap="YlGnBu", norm=norm, edgecolors="0.85", linewidths=0.2, zorder=2)
        ax.add_collection(pc)
        mappable = pc
        draw_arena(ax, world)
        ax.set_title(name)
    if mappable is not None:
        cb = fig.colorbar(mappable, ax=axes, fraction=0.03, pad=0.02)
        cb.set_label("share of time in cell (%)")
    return _save(fig, stem)


def trajectory_figure(paths: dict[str, list[np.ndarray]], wall: dict[str, list[bool]], world: World, stem,
                      max_per_condition: int = 30) -> list[pathlib.Path]:
    """Prey paths of each condition: wall-following episodes solid blue, the others dashed red (the first
    ``max_per_condition`` of each condition)."""
    names = list(paths)
    fig, axes = _grid(len(names))
    for ax, name in zip(axes, names):
        draw_arena(ax, world)
        n_wall = 0
        shown = list(zip(paths[name], wall[name]))[:max_per_condition]
        for xy, w in shown:
            n_wall += int(w)
            ax.plot(xy[:, 0], xy[:, 1], color=WALL_BLUE if w else OTHER_RED, linestyle="-" if w else "--",
                    linewidth=0.9 if w else 0.7, alpha=0.8, zorder=4)
        ax.set_title(f"{name}: {n_wall}/{len(shown)} wall-following")
    handles = [plt.Line2D([], [], color=WALL_BLUE, linestyle="-", label="wall-following (> 70 % within 0.1)"),
               plt.Line2D([], [], color=OTHER_RED, linestyle="--", label="not wall-following")]
    fig.legend(handles=handles, loc="lower center", ncol=2, frameon=False, bbox_to_anchor=(0.5, -0.02))
    return _save(fig, stem)


def length_histograms(lengths: dict[str, np.ndarray], stem, dt_s: dict[str, float] | None = None,
                      max_steps: int = 300) -> list[pathlib.Path]:
    """Histograms of the episode length (steps to the goal, successful episodes), one row per condition on a
    shared axis, with the median marked."""
    names = list(lengths)
    fig, axes = plt.subplots(len(names), 1, figsize=(6, 1.3 * len(names) + 0.6), sharex=True, squeeze=False)
    finite = [v[np.isfinite(v)] for v in lengths.values()]
    top = max([float(v.max()) for v in finite if v.size] + [10.0])
    top = min(max_steps, top)
    bins = np.arange(0, math.ceil(top) + 2) - 0.5 if top <= 80 else np.linspace(0, top + 1, 60)
    for ax, name, v in zip(axes[:, 0], names, finite):
        if v.size:
            ax.hist(v, bins=bins, color="0.45", edgecolor="black", linewidth=0.4)
            ax.axvline(float(np.median(v)), color="black", linestyle="--", linewidth=1)
        else:
            ax.text(0.5, 0.5, "no successful episode", transform=ax.transAxes, ha="center", va="center")
            ax.set_yticks([])
        sec = f", dt {dt_s[name]:.3g} s" if dt_s and name in dt_s else ""
        ax.set_ylabel("episodes")
        ax.set_title(f"{name} (n = {v.size} successful{sec}; dashed: median)", loc="left")
    axes[-1, 0].set_xlabel("steps to the goal")
    fig.tight_layout()
    return _save(fig, stem)


def detection_figure(curves: dict[str, np.ndarray], stem, window: int = 8) -> list[pathlib.Path]:
    """Mean change of the goal distance around the first predator detection (k = −window…window steps), with
    the ±1 s.d. band shaded; one line style per condition."""
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    k = np.arange(-window, window + 1)
    plotted = 0
    for i, (name, c) in enumerate(curves.items()):
        if c.size == 0 or not np.isfinite(c).any():
            continue
        with np.errstate(all="ignore"):
            cnt = np.isfinite(c).sum(0)
            mean = np.where(cnt > 0, np.nansum(c, 0) / np.maximum(cnt, 1), np.nan)
            sd = np.sqrt(np.where(cnt > 1, np.nansum((c - mean) ** 2, 0) / np.maximum(cnt - 1, 1), 0.0))
        grey = str(0.15 + 0.55 * (i % 4) / 3)
        ax.plot(k, mean, color=grey, linestyle=LINESTYLES[i % len(LINESTYLES)], marker=MARKERS[i % len(MARKERS)],
                markersize=3, label=f"{name} (n = {c.shape[0]})")
        ax.fill_between(k, mean - sd, mean + sd, color=grey, alpha=0.15, linewidth=0)
        plotted += 1
    ax.axvline(0, color="black", linewidth=0.8)
    ax.axhline(0, color="black", linewidth=0.5, linestyle=":")
    ax.set_xlabel("steps from the first predator detection")
    ax.set_ylabel("goal distance change (arena units)")
    ax.set_title("before / after detection (mean ± 1 s.d.)")
    if plotted:
        ax.legend(frameon=False, fontsize=7)
    else:
        ax.text(0.5, 0.5, "no episode saw the predator", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    return _save(fig, stem)


def first_steps_figure(points: dict[str, np.ndarray], world: World, stem) -> list[pathlib.Path]:
    """Positions of the first three steps (markers o, s, ^ for steps 1, 2, 3) with their mean as a star, one
    panel per condition, zoomed on the start area."""
    names = list(points)
    fig, axes = _grid(len(names))
    allp = np.concatenate([p.reshape(-1, 2) for p in points.values()] + [np.array([[0.05, 0.5]])], 0)
    allp = allp[np.isfinite(allp).all(1)]
    x0, x1 = max(-0.02, allp[:, 0].min() - 0.05), min(1.02, allp[:, 0].max() + 0.05)
    y0, y1 = allp[:, 1].min() - 0.05, allp[:, 1].max() + 0.05
    span = max(x1 - x0, y1 - y0, 0.2)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    shades = ["0.1", "0.4", "0.65"]
    for ax, name in zip(axes, names):
        draw_arena(ax, world)
        p = points[name]
        for j in range(p.shape[1]):
            q = p[:, j]
            q = q[np.isfinite(q).all(1)]
            if not q.size:
                continue
            ax.scatter(q[:, 0], q[:, 1], s=10, marker=MARKERS[j], facecolors="none", edgecolors=shades[j % 3],
                       linewidths=0.8, zorder=5, label=f"step {j + 1}")
            m = q.mean(0)
            ax.scatter([m[0]], [m[1]], s=120, marker="*", color=shades[j % 3], edgecolors="black", linewidths=0.6,
                       zorder=7)
            ax.annotate(str(j + 1), m, xytext=(4, 4), textcoords="offset points", fontsize=7)
        ax.set_xlim(cx - span / 2, cx + span / 2)
        ax.set_ylim(cy - span / 2, cy + span / 2)
        ax.set_title(name)
    handles = [plt.Line2D([], [], marker=MARKERS[j], linestyle="none", markerfacecolor="none",
                          markeredgecolor=shades[j], label=f"step {j + 1}") for j in range(3)]
    handles.append(plt.Line2D([], [], marker="*", linestyle="none", color="0.4", markeredgecolor="black",
                              markersize=10, label="mean"))
    fig.legend(handles=handles, loc="lower center", ncol=4, frameon=False, bbox_to_anchor=(0.5, -0.03))
    return _save(fig, stem)
