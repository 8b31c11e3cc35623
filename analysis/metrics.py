"""The paper's behaviour metrics as pure functions over :class:`cellworld.trajectory.Trajectories`, and the one set
of them that every table reads (:func:`population_metrics`).

Common rules (docs/ANALYSIS.md §3): positions are the prey centre ``prey_pose[..., :2]`` (arena units) of each
valid state, from t = 0 up to and including the **first** state with ``goal_reached`` (a frozen tail after the
goal, e.g. from ``episode_mode=fixed_length``, is dropped: :func:`analysed_mask`). A position's **cell** is the
nearest free cell centre (index 0…F−1 into ``World.free_ids``, F = 295 for 21_05). Time is counted in env steps
(0.25 s for mouse data; ``meta["dt_s"]`` for rollouts). Per-episode functions return a tensor [E] (NaN where
undefined); pooled functions return a float.

Statistics across seeds (intervals, tests) live in :mod:`analysis.study`.
"""
from __future__ import annotations

import math
import torch

from cellworld import geometry as geo
from cellworld.trajectory import Trajectories
from cellworld.world import World

GOAL = (1.0, 0.5)


# ---------------------------------------------------------------------------------------------- basics
def goal_step(traj: Trajectories) -> torch.Tensor:
    """[E] long: the first valid step t with ``goal_reached`` (−1 if the goal is never reached)."""
    g = traj["goal_reached"] & traj.mask
    t = torch.arange(traj.horizon).expand_as(g)
    first = torch.where(g, t, torch.full_like(t, traj.horizon)).min(1).values
    return torch.where(first < traj.horizon, first, torch.full_like(first, -1))


def end_step(traj: Trajectories) -> torch.Tensor:
    """[E] long: the last analysed step: the first goal step if the goal is reached, else the length L."""
    g = goal_step(traj)
    return torch.where(g >= 0, g, traj.length)


def analysed_mask(traj: Trajectories) -> torch.Tensor:
    """[E, T] bool: valid states t ≤ :func:`end_step` (the frozen tail after the goal is excluded)."""
    t = torch.arange(traj.horizon).unsqueeze(0)
    return traj.mask & (t <= end_step(traj).unsqueeze(1))


def positions(traj: Trajectories) -> torch.Tensor:
    """[E, T, 2] float64 prey positions (arena units)."""
    return traj["prey_pose"][..., :2].to(torch.float64)


def cells(traj: Trajectories, world: World | None = None) -> torch.Tensor:
    """[E, T] long: index (0…F−1) of the free cell whose centre is nearest to the prey (ties: lowest index)."""
    world = world or World.load(traj.meta.get("world", "21_05"))
    return geo.CentreGrid(world.centres[world.free_ids].to(torch.float64))(positions(traj))


# ---------------------------------------------------------------------------------------------- outcome
def reached_goal(traj: Trajectories) -> torch.Tensor:
    """[E] bool: the episode reaches the goal (prey within 0.1 of (1, 0.5)) within its valid steps (≤ 300 for the
    env), puffs allowed. Its mean is the **goal rate** (not the paper's success)."""
    return goal_step(traj) >= 0


def puff_count(traj: Trajectories) -> torch.Tensor:
    """[E] float — **puffs per episode**: number of analysed states with ``puffed`` (puffs on the steps into
    t = 1…end)."""
    return (traj["puffed"] & analysed_mask(traj)).sum(1).to(torch.float64)


def success(traj: Trajectories) -> torch.Tensor:
    """[E] bool — **success** as the paper defines it: "reached the goal without being captured" (a capture is a
    puff), i.e. :func:`reached_goal` with zero puffs (the env's ``is_success``)."""
    return reached_goal(traj) & (puff_count(traj) == 0)


#: the paper's episode-length filter (steps): "episodes with length between 5 and 50"
LENGTH_FILTER = (5, 50)


def episode_length(traj: Trajectories, failures: float | None = None,
                   between: tuple[int, int] | None = None, successful: bool = False) -> torch.Tensor:
    """[E] float — **episode length** in steps: the first goal step of episodes that reach the goal (puffed or
    not). Failures are NaN (excluded) by default, or count as ``failures`` steps (e.g. 300). ``between=(lo, hi)``
    keeps only the goal-reaching episodes with lo ≤ length ≤ hi (the paper's filter :data:`LENGTH_FILTER`; the
    others are NaN). ``successful``: only the successful episodes (:func:`success`: goal without a puff) count as
    reaching the goal; puffed ones are failures. Seconds = steps × ``traj.dt_s``."""
    g = goal_step(traj).to(torch.float64)
    if successful:
        g = torch.where(success(traj), g, torch.full_like(g, -1.0))
    fill = math.nan if failures is None else float(failures)
    out = torch.where(g >= 0, g, torch.full_like(g, fill))
    if between is not None:
        lo, hi = between
        out = torch.where((g >= lo) & (g <= hi), out, torch.full_like(out, math.nan))
    return out


#: a step whose displacement is below this (arena units per step) is still: the shipped mice's steps are either
#: < 0.01 (standing, ~0.001) or > 0.015 (moving, 0.03-0.2 per 0.25 s)
STILL_STEP = 0.01


def moving_steps_to_goal(traj: Trajectories, still: float = STILL_STEP) -> torch.Tensor:
    """[E] float: steps to the first goal state whose displacement is at least ``still`` (the episode length
    without its waiting periods); NaN for episodes that do not reach the goal."""
    xy = positions(traj)
    step = (xy[:, 1:] - xy[:, :-1]).norm(dim=-1)                       # [E, T - 1]: step into state t + 1
    g = goal_step(traj)
    before = torch.arange(step.shape[1]).unsqueeze(0) < g.unsqueeze(1)
    n = ((step >= still) & before).sum(1).to(torch.float64)
    return torch.where(g >= 0, n, torch.full_like(n, math.nan))


# ---------------------------------------------------------------------------------------------- space use
def visit_counts(traj: Trajectories, world: World | None = None) -> torch.Tensor:
    """[E, F] float64: number of analysed states of each episode in each free cell (time-weighted occupancy,
    one count per 0.25-s state, t = 0 included)."""
    world = world or World.load(traj.meta.get("world", "21_05"))
    c = cells(traj, world)
    m = analysed_mask(traj)
    out = torch.zeros(len(traj), world.num_free, dtype=torch.float64)
    out.scatter_add_(1, c, m.to(torch.float64))
    return out


def space_explored(counts: torch.Tensor) -> float:
    """Space explored, **pooled** = |union over the episodes of the free cells visited| / F, from
    :func:`visit_counts` [E, F]. Grows with the number of episodes: compare at a matched N
    (:func:`space_explored_matched`)."""
    return float((counts.sum(0) > 0).to(torch.float64).mean())


def space_explored_per_episode(counts: torch.Tensor) -> torch.Tensor:
    """[E] float — **space explored** as the paper reports it ("on average"): share of the F free cells visited
    by each episode alone; its mean over episodes is the figure."""
    return (counts > 0).to(torch.float64).mean(1)


def space_explored_matched(counts: torch.Tensor, n: int, draws: int = 200,
                           generator: torch.Generator | None = None) -> float:
    """Pooled space explored of ``n`` episodes drawn without replacement, averaged over ``draws`` subsets (to
    compare conditions at equal episode counts); equals :func:`space_explored` if n ≥ E."""
    w = _subsets(counts.shape[0], n, draws, generator or torch.Generator().manual_seed(0))
    return float(((w @ visited(counts).to(torch.float64)) > 0).to(torch.float64).mean())


def occupancy(counts: torch.Tensor) -> torch.Tensor:
    """[F] float64: pooled occupancy distribution, Σ_e counts / Σ counts (no smoothing)."""
    total = counts.sum(0)
    return total / total.sum().clamp_min(1e-300)


def histogram_intersection(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """**Time-weighted occupancy intersection** (secondary; *not* the paper's coverage overlap, which ignores how
    often a cell is visited: :func:`set_overlap`) = Σ_c min(p_c, q_c) of two occupancy distributions over the free
    cells (each summing to 1); symmetric, in [0, 1] (× 100 for %). Broadcasts over leading dims."""
    return torch.minimum(p, q).sum(-1)


def js_divergence(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Jensen–Shannon **divergence in base 2** (bits, in [0, 1]): ½ KL(p‖m) + ½ KL(q‖m), m = (p + q)/2, with
    0·log 0 = 0. (Not scipy's ``jensenshannon``, which returns the square-root distance in nats.)"""
    m = 0.5 * (p + q)

    def kl(a, b):
        return torch.where(a > 0, a * (torch.log2(a.clamp_min(1e-300)) - torch.log2(b.clamp_min(1e-300))),
                           torch.zeros_like(a)).sum(-1)
    return 0.5 * kl(p, m) + 0.5 * kl(q, m)


def visited(counts: torch.Tensor) -> torch.Tensor:
    """[E, F] bool: the free cells of counts [E, F] > 0 (:func:`visit_counts` or :func:`path_cells`)."""
    return counts > 0


def path_cells(traj: Trajectories, world: World | None = None, substeps: int = 16,
               chunk: int = 64) -> torch.Tensor:
    """[E, F] bool: the free cells the prey's path **passes through**: every analysed state's cell and the cells
    of ``substeps`` evenly spaced points on each segment p_t → p_{t+1} (0.15 / 16 ≈ 0.01 arena units apart at
    the prey's top speed, a fifth of a cell). The set measures (space explored, coverage overlap) use it, so that
    "been to a cell" does not depend on the sampling rate: a mouse sampled every 0.25 s moves a few hundredths
    per sample, an agent up to 0.15, skipping cells between samples."""
    world = world or World.load(traj.meta.get("world", "21_05"))
    nearest = geo.CentreGrid(world.centres[world.free_ids].to(torch.float64))
    xy, m = positions(traj), analysed_mask(traj)
    frac = torch.arange(substeps, dtype=torch.float64) / substeps                     # [K]
    out = torch.zeros(len(traj), world.num_free, dtype=torch.bool)
    for i in range(0, len(traj), chunk):
        p, mm = xy[i:i + chunk], m[i:i + chunk]
        a, b = p[:, :-1], p[:, 1:]
        seg = mm[:, 1:] & mm[:, :-1]                                                  # [e, T-1]
        pts = a.unsqueeze(2) + (b - a).unsqueeze(2) * frac.view(1, 1, -1, 1)         # [e, T-1, K, 2]
        pts, ok = torch.cat([pts.flatten(1, 2), p], 1), torch.cat([seg.repeat_interleave(substeps, 1), mm], 1)
        e = torch.arange(p.shape[0]).unsqueeze(1).expand_as(ok)[ok]                  # only the analysed points
        out[i + e, nearest(pts[ok])] = True
    return out


def set_overlap(cells_a: torch.Tensor, cells_m: torch.Tensor) -> dict[str, torch.Tensor]:
    """**Coverage overlap** of visited-cell sets (the paper's overlap is about "whether both agents have been to
    the same states", not how often): A, M [..., F] bool (agent, mice). Returns, broadcast over leading dims:

    * ``jaccard`` = |A ∩ M| / |A ∪ M| (primary: symmetric, so neither staying put nor visiting everything scores);
    * ``mice_cells`` = |A ∩ M| / |M| (share of the mice's cells the agent visits; a random walker maximises it);
    * ``agent_cells`` = |A ∩ M| / |A| (share of the agent's cells the mice visit; staying in the start cell
      scores 100 %).
    NaN where a denominator is 0."""
    a, m = cells_a.to(torch.float64), cells_m.to(torch.float64)
    inter = (a * m).sum(-1)
    union = ((a + m) > 0).to(torch.float64).sum(-1)
    div = lambda x, y: torch.where(y > 0, x / y.clamp_min(1), torch.full_like(x, math.nan))  # noqa: E731
    return {"jaccard": div(inter, union), "mice_cells": div(inter, m.sum(-1)), "agent_cells": div(inter, a.sum(-1))}


def _subsets(e: int, n: int, draws: int, generator: torch.Generator) -> torch.Tensor:
    """[D, E] float64 0/1: ``draws`` random subsets of n of E episodes (one subset, all of them, if n ≥ E)."""
    if n >= e:
        return torch.ones(1, e, dtype=torch.float64)
    keys = torch.rand(draws, e, generator=generator).argsort(1)[:, :n]
    return torch.zeros(draws, e, dtype=torch.float64).scatter_(1, keys, 1.0)


def matched_set_overlap(counts_a: torch.Tensor, counts_m: torch.Tensor, n: int | None = None, draws: int = 200,
                        generator: torch.Generator | None = None) -> dict[str, float]:
    """:func:`set_overlap` of the cells visited by n agent episodes and n mouse episodes (``counts`` [E, F] of
    :func:`path_cells` or :func:`visit_counts`),
    averaged over ``draws`` random subsets of each (n defaults to the smaller episode count), so that a condition
    with more episodes does not cover more cells by number alone."""
    ea, em = counts_a.shape[0], counts_m.shape[0]
    n = min(ea, em) if n is None else min(int(n), ea, em)
    if n == 0:
        return {k: math.nan for k in ("jaccard", "mice_cells", "agent_cells")}
    g = generator or torch.Generator().manual_seed(0)
    wa, wm = _subsets(ea, n, draws, g), _subsets(em, n, draws, g)
    a = (wa @ visited(counts_a).to(torch.float64)) > 0          # [Da, F]
    m = (wm @ visited(counts_m).to(torch.float64)) > 0          # [Dm, F]
    d = max(a.shape[0], m.shape[0])
    a, m = a.expand(d, -1) if a.shape[0] == 1 else a, m.expand(d, -1) if m.shape[0] == 1 else m
    return {k: float(torch.nanmean(v)) for k, v in set_overlap(a, m).items()}


def self_overlap(cells_: torch.Tensor, n: int, draws: int = 200,
                 generator: torch.Generator | None = None) -> float:
    """The reference's overlap with itself: the mean Jaccard (:func:`set_overlap`) of the visited cells of two
    disjoint random sets of ``n`` of its episodes (``cells_`` [E, F]; n is capped at E // 2), over ``draws``
    splits: the ceiling of an agent's overlap with this reference at that n (a second set of mice overlaps the
    first this much). NaN with fewer than 2 episodes."""
    e = cells_.shape[0]
    n = min(int(n), e // 2)
    if n == 0:
        return math.nan
    g = generator or torch.Generator().manual_seed(0)
    order = torch.rand(draws, e, generator=g).argsort(1)
    pick = lambda idx: torch.zeros(draws, e, dtype=torch.float64).scatter_(1, idx, 1.0)  # noqa: E731
    v = visited(cells_).to(torch.float64)
    a, b = (pick(order[:, :n]) @ v) > 0, (pick(order[:, n:2 * n]) @ v) > 0
    return float(torch.nanmean(set_overlap(a, b)["jaccard"]))


# ---------------------------------------------------------------------------------------------- wall use
def wall_distance(traj: Trajectories) -> torch.Tensor:
    """[E, T] float64: distance of the prey to the outer arena wall (the 6 edges of the hexagon centred at
    (0.5, 0.5), circumradius 0.5), arena units; occlusions are not walls."""
    return geo.distance_to_wall(positions(traj))


def wall_fraction(traj: Trajectories, threshold: float = 0.1) -> torch.Tensor:
    """[E] float: share of the analysed states with :func:`wall_distance` ≤ ``threshold`` (0.1)."""
    m = analysed_mask(traj)
    near = (wall_distance(traj) <= threshold) & m
    return near.sum(1).to(torch.float64) / m.sum(1).clamp_min(1).to(torch.float64)


def wall_following(traj: Trajectories, threshold: float = 0.1, share: float = 0.7) -> torch.Tensor:
    """[E] bool — **wall-following**: more than ``share`` (70 %) of the analysed states lie within ``threshold``
    (0.1) of the outer wall (:func:`wall_fraction` > 0.7). Its mean is the share of wall-following trajectories."""
    return wall_fraction(traj, threshold) > share


def occlusion_distance(traj: Trajectories, world: World | None = None, chunk: int = 4096) -> torch.Tensor:
    """[E, T] float64: distance from the prey to the nearest occluded cell hexagon (0 inside one), arena units.
    Computed once per distinct position (padding, waiting and frozen tails repeat one), the same bit for bit."""
    world = world or World.load(traj.meta.get("world", "21_05"))
    occ = world.occluder_centres.to(torch.float64)
    xy = positions(traj)
    flat, again = torch.unique(xy.reshape(-1, 2), dim=0, return_inverse=True)
    if occ.numel() == 0:
        return torch.full(xy.shape[:-1], math.inf, dtype=torch.float64)
    verts = geo.hexagon_vertices(occ)  # [O, 6, 2]
    p, q = verts, verts.roll(-1, dims=1)
    out = torch.empty(flat.shape[0], dtype=torch.float64)
    for i in range(0, flat.shape[0], chunk):
        c = flat[i:i + chunk].view(-1, 1, 1, 2)
        d = geo.point_segment_distance(c, p.unsqueeze(0), q.unsqueeze(0)).amin((-1, -2))
        inside = geo.point_in_cells(flat[i:i + chunk], occ)
        out[i:i + chunk] = torch.where(inside, torch.zeros_like(d), d)
    return out[again].view(xy.shape[:-1])


def occlusion_fraction(traj: Trajectories, threshold: float = 0.1, world: World | None = None) -> torch.Tensor:
    """[E] float — **time near obstacles** (cover use): share of analysed states within ``threshold`` (0.1) of an
    occluded cell hexagon (:func:`occlusion_distance`)."""
    m = analysed_mask(traj)
    near = (occlusion_distance(traj, world) <= threshold) & m
    return near.sum(1).to(torch.float64) / m.sum(1).clamp_min(1).to(torch.float64)


def occlusion_mean_distance(traj: Trajectories, world: World | None = None) -> torch.Tensor:
    """[E] float: mean over the analysed states of :func:`occlusion_distance` (arena units). In 21_05 almost
    every point is within 0.1 of some obstacle, so this is more telling than :func:`occlusion_fraction`."""
    m = analysed_mask(traj)
    d = torch.where(m, occlusion_distance(traj, world), torch.zeros(m.shape, dtype=torch.float64))
    return d.sum(1) / m.sum(1).clamp_min(1).to(torch.float64)


# ---------------------------------------------------------------------------------------------- waiting
def _start_displacement(traj: Trajectories) -> torch.Tensor:
    xy = positions(traj)
    return (xy - xy[:, :1]).norm(dim=-1)  # [E, T]


def waiting(traj: Trajectories, radius: float = 0.1, steps: int = 6) -> torch.Tensor:
    """[E] bool — **waiting**: the prey stays within ``radius`` (0.1) of its start position p_0 for the first
    ``steps`` (6) steps: max over t = 1…6 of ‖p_t − p_0‖ < 0.1. Episodes ending before step 6 (end step < 6,
    e.g. a goal in 5 steps) do not wait. Its mean is the waiting incidence."""
    end = end_step(traj)
    d = _start_displacement(traj)
    if traj.horizon <= steps:
        return torch.zeros(len(traj), dtype=torch.bool)
    return (d[:, 1:steps + 1].amax(1) < radius) & (end >= steps)


def leave_latency(traj: Trajectories, radius: float = 0.1) -> torch.Tensor:
    """[E] float: first step t with ‖p_t − p_0‖ ≥ ``radius`` (steps; NaN if the prey never leaves the disc)."""
    d = _start_displacement(traj)
    out = (d >= radius) & analysed_mask(traj)
    t = torch.arange(traj.horizon).expand_as(out)
    first = torch.where(out, t, torch.full_like(t, traj.horizon)).min(1).values.to(torch.float64)
    return torch.where(first < traj.horizon, first, torch.full_like(first, math.nan))


def slow_steps(traj: Trajectories, threshold: float = 0.1, steps: int = 6) -> torch.Tensor:
    """[E] float: number of steps t in 1…``steps`` (that exist) whose displacement ‖p_t − p_{t−1}‖ < ``threshold``
    ("distance changes under 0.1 units within the first six steps", counted per step)."""
    xy = positions(traj)
    if traj.horizon < 2:
        return torch.zeros(len(traj), dtype=torch.float64)
    step = (xy[:, 1:] - xy[:, :-1]).norm(dim=-1)[:, :steps]
    ok = analysed_mask(traj)[:, 1:steps + 1]
    return ((step < threshold) & ok).sum(1).to(torch.float64)


# ---------------------------------------------------------------------------------------------- detection
def goal_distance(traj: Trajectories) -> torch.Tensor:
    """[E, T] float64: distance of the prey to the goal (1, 0.5)."""
    return (positions(traj) - torch.tensor(GOAL, dtype=torch.float64)).norm(dim=-1)


def detection_step(traj: Trajectories) -> torch.Tensor:
    """[E] long: t_d = the first analysed step with the predator visible (−1 if never)."""
    v = traj["predator_visible"] & analysed_mask(traj)
    t = torch.arange(traj.horizon).expand_as(v)
    first = torch.where(v, t, torch.full_like(t, traj.horizon)).min(1).values
    return torch.where(first < traj.horizon, first, torch.full_like(first, -1))


def detection_response(traj: Trajectories, window: int = 4) -> dict[str, torch.Tensor]:
    """**Before/after detection** (per episode, NaN without detection), windows of ``window`` steps (4 = 1 s at
    0.25 s) clipped to the analysed episode [0, end]:

    * ``delta_after``  = d_goal(min(t_d + 4, end)) − d_goal(t_d)  (arena units; > 0: moved away from the goal);
    * ``delta_before`` = d_goal(t_d) − d_goal(max(t_d − 4, 0));
    * ``retreat`` = delta_after > 0 (float 1/0, NaN without detection);
    * ``detected`` (bool) and ``t_d`` (long, −1 without detection).
    """
    td = detection_step(traj)
    end = end_step(traj)
    d = goal_distance(traj)
    has = td >= 0
    t0 = td.clamp_min(0)
    after = torch.minimum(t0 + window, end)
    before = (t0 - window).clamp_min(0)
    g = lambda t: d.gather(1, t.unsqueeze(1)).squeeze(1)
    nan = torch.full_like(g(t0), math.nan)
    da = torch.where(has, g(after) - g(t0), nan)
    db = torch.where(has, g(t0) - g(before), nan)
    return {"t_d": td, "detected": has, "delta_after": da, "delta_before": db,
            "retreat": torch.where(has, (da > 0).to(torch.float64), nan)}


def detection_curve(traj: Trajectories, window: int = 8) -> torch.Tensor:
    """[E, 2·window + 1] float64: d_goal(t_d + k) − d_goal(t_d) for k = −window…window (NaN outside the analysed
    episode or without detection): the before/after-detection curve."""
    td = detection_step(traj)
    end = end_step(traj)
    d = goal_distance(traj)
    k = torch.arange(-window, window + 1)
    t = td.unsqueeze(1) + k.unsqueeze(0)
    ok = (td.unsqueeze(1) >= 0) & (t >= 0) & (t <= end.unsqueeze(1))
    vals = d.gather(1, t.clamp(0, traj.horizon - 1)) - d.gather(1, td.clamp_min(0).unsqueeze(1))
    return torch.where(ok, vals, torch.full_like(vals, math.nan))


# ---------------------------------------------------------------------------------------------- first steps
def first_steps(traj: Trajectories, k: int = 3) -> torch.Tensor:
    """[E, k, 2] float64: prey positions p_1…p_k (the spatial distribution of the first three steps; NaN where
    the analysed episode is shorter). Mean position per step: ``torch.nanmean(first_steps(traj), 0)``."""
    xy = positions(traj)
    out = torch.full((len(traj), k, 2), math.nan, dtype=torch.float64)
    m = analysed_mask(traj)
    n = min(k, traj.horizon - 1)
    if n > 0:
        ok = m[:, 1:n + 1].unsqueeze(-1)
        out[:, :n] = torch.where(ok, xy[:, 1:n + 1], out[:, :n])
    return out


def first_step_spread(traj: Trajectories, k: int = 3) -> torch.Tensor:
    """[k] float: mean distance of the step-j positions from their mean position (arena units), j = 1…k."""
    fs = first_steps(traj, k)
    mean = torch.nanmean(fs, 0, keepdim=True)
    return torch.nanmean((fs - mean).norm(dim=-1), 0)


# ---------------------------------------------------------------------------------------------- one population
def reference(traj: Trajectories, world: World) -> dict[str, torch.Tensor]:
    """What the overlap metrics need of the mouse reference: {"counts": :func:`visit_counts`, "cells":
    :func:`path_cells`} (each [Em, F])."""
    return {"counts": visit_counts(traj, world), "cells": path_cells(traj, world)}


def population_metrics(traj: Trajectories, mice: dict | None, world: World, matched_n: int,
                       draws: int = 200, seed: int = 0) -> dict[str, float]:
    """Every metric of one population of episodes (one seed of an agent, or all mouse episodes) as a float; the
    statistics across seeds (:mod:`analysis.study`) and the report both read this one dict, so the same cell is
    the same statistic everywhere. ``mice``: the mouse reference (:func:`reference`; None: no overlap keys);
    ``matched_n``: episodes per side for the pooled space explored and the set overlaps."""
    counts, cells_ = visit_counts(traj, world), path_cells(traj, world)
    det = detection_response(traj)
    mean = lambda v: float(torch.nanmean(v.to(torch.float64))) if len(v) else math.nan  # noqa: E731
    g = torch.Generator().manual_seed(int(seed))
    length = episode_length(traj, between=LENGTH_FILTER)
    out = {"n_episodes": float(len(traj)),
           "success": mean(success(traj)), "goal_rate": mean(reached_goal(traj)), "puffs": mean(puff_count(traj)),
           "episode_length": mean(length),
           "n_length": float(torch.isfinite(length).sum()),
           "episode_length_success": mean(episode_length(traj, between=LENGTH_FILTER, successful=True)),
           "n_length_success": float(torch.isfinite(episode_length(traj, between=LENGTH_FILTER,
                                                                   successful=True)).sum()),
           "episode_length_all": mean(episode_length(traj)),
           "episode_length_failures_300": mean(episode_length(traj, failures=traj.meta.get("max_steps") or 300)),
           "space_explored": mean(space_explored_per_episode(cells_)),
           "space_explored_pooled": space_explored_matched(cells_, matched_n, draws, g),
           "space_explored_pooled_all": space_explored(cells_)}
    if mice is not None:
        so = matched_set_overlap(cells_, mice["cells"], matched_n, draws, g)
        p, q = occupancy(mice["counts"]), occupancy(counts)
        out |= {"overlap_jaccard": so["jaccard"], "overlap_mice_cells": so["mice_cells"],
                "overlap_agent_cells": so["agent_cells"],
                "occupancy_intersection": float(histogram_intersection(p, q)),
                "js_divergence": float(js_divergence(p, q))}
    return out | {"wall_following": mean(wall_following(traj)), "wall_fraction": mean(wall_fraction(traj)),
                  "occlusion_mean_distance": mean(occlusion_mean_distance(traj, world)),
                  "waiting": mean(waiting(traj)), "leave_latency": mean(leave_latency(traj)),
                  "slow_steps": mean(slow_steps(traj)), "detected": mean(det["detected"]),
                  "delta_before": mean(det["delta_before"]), "delta_after": mean(det["delta_after"]),
                  "retreat": mean(det["retreat"])}
