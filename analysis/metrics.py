"""The paper's behaviour metrics as pure functions over :class:`cellworld.trajectory.Trajectories`, with bootstrap
confidence intervals.

Common rules (docs/ANALYSIS.md §3): positions are the prey centre ``prey_pose[..., :2]`` (arena units) of each
valid state, from t = 0 up to and including the **first** state with ``goal_reached`` (a frozen tail after the
goal, e.g. from ``episode_mode=fixed_length``, is dropped: :func:`analysed_mask`). A position's **cell** is the
nearest free cell centre (index 0…F−1 into ``World.free_ids``, F = 295 for 21_05). Time is counted in env steps
(0.25 s for mouse data; ``meta["dt_s"]`` for rollouts). Per-episode functions return a tensor [E] (NaN where
undefined); pooled functions return a float.

Bootstrap (:func:`bootstrap`): resamples are weight matrices W [R, E] (how often each episode is drawn).
``level="episode"``: episodes are resampled with replacement (units ignored). ``level="unit"``: units (seeds for agents, mice for data) are resampled with
replacement, then episodes within each drawn unit (two-stage). CIs are percentile intervals.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence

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
    return geo.nearest_centre(positions(traj), world.centres[world.free_ids].to(torch.float64))


# ---------------------------------------------------------------------------------------------- outcome
def success(traj: Trajectories) -> torch.Tensor:
    """[E] bool — **success**: the episode reaches the goal (prey within 0.1 of (1, 0.5)) within its valid steps
    (≤ 300 for the env), puffs allowed. The success rate is its mean."""
    return goal_step(traj) >= 0


def puff_count(traj: Trajectories) -> torch.Tensor:
    """[E] float — **puffs per episode**: number of analysed states with ``puffed`` (puffs on the steps into
    t = 1…end)."""
    return (traj["puffed"] & analysed_mask(traj)).sum(1).to(torch.float64)


def survival(traj: Trajectories) -> torch.Tensor:
    """[E] bool — **survival**: goal reached with zero puffs (the env's ``is_success``)."""
    return success(traj) & (puff_count(traj) == 0)


def episode_length(traj: Trajectories, failures: float | None = None) -> torch.Tensor:
    """[E] float — **episode length** in steps: the first goal step for successful episodes. Failures are NaN
    (excluded) by default, or count as ``failures`` steps (e.g. 300). Seconds = steps × ``traj.dt_s``."""
    g = goal_step(traj).to(torch.float64)
    fill = math.nan if failures is None else float(failures)
    return torch.where(g >= 0, g, torch.full_like(g, fill))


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
    """**Space explored** (pooled) = |union over the episodes of the free cells visited| / F, from
    :func:`visit_counts` [E, F]. Pooled over the episodes given (report their number N)."""
    return float((counts.sum(0) > 0).to(torch.float64).mean())


def space_explored_per_episode(counts: torch.Tensor) -> torch.Tensor:
    """[E] float: share of the F free cells visited by each episode alone."""
    return (counts > 0).to(torch.float64).mean(1)


def space_explored_matched(counts: torch.Tensor, n: int, draws: int = 200,
                           generator: torch.Generator | None = None) -> float:
    """Pooled space explored of ``n`` episodes drawn without replacement, averaged over ``draws`` subsets (to
    compare conditions at equal episode counts); equals :func:`space_explored` if n ≥ E."""
    e = counts.shape[0]
    if n >= e:
        return space_explored(counts)
    g = generator or torch.Generator().manual_seed(0)
    visited = (counts > 0).to(torch.float64)
    keys = torch.rand(draws, e, generator=g).argsort(1)[:, :n]
    w = torch.zeros(draws, e, dtype=torch.float64).scatter_(1, keys, 1.0)
    return float(((w @ visited) > 0).to(torch.float64).mean())


def occupancy(counts: torch.Tensor) -> torch.Tensor:
    """[F] float64: pooled occupancy distribution, Σ_e counts / Σ counts (no smoothing)."""
    total = counts.sum(0)
    return total / total.sum().clamp_min(1e-300)


def histogram_intersection(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """**Visitation overlap** (the paper's coverage overlap, docs/ANALYSIS.md §3) = Σ_c min(p_c, q_c) of two
    occupancy distributions over the free cells (each summing to 1); symmetric, in [0, 1] (× 100 for %).
    Broadcasts over leading dims."""
    return torch.minimum(p, q).sum(-1)


def js_divergence(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Jensen–Shannon **divergence in base 2** (bits, in [0, 1]): ½ KL(p‖m) + ½ KL(q‖m), m = (p + q)/2, with
    0·log 0 = 0. (Not scipy's ``jensenshannon``, which returns the square-root distance in nats.)"""
    m = 0.5 * (p + q)

    def kl(a, b):
        return torch.where(a > 0, a * (torch.log2(a.clamp_min(1e-300)) - torch.log2(b.clamp_min(1e-300))),
                           torch.zeros_like(a)).sum(-1)
    return 0.5 * kl(p, m) + 0.5 * kl(q, m)


def coverage_jaccard(counts_a: torch.Tensor, counts_b: torch.Tensor) -> float:
    """Set overlap of visited cells (secondary): |A ∩ B| / |A ∪ B|, A and B the free cells visited by the pooled
    episodes of each population."""
    a, b = counts_a.sum(0) > 0, counts_b.sum(0) > 0
    union = (a | b).sum()
    return float((a & b).sum() / union) if int(union) else math.nan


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
    """[E, T] float64: distance from the prey to the nearest occluded cell hexagon (0 inside one), arena units."""
    world = world or World.load(traj.meta.get("world", "21_05"))
    occ = world.occluder_centres.to(torch.float64)
    xy = positions(traj)
    flat = xy.reshape(-1, 2)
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
    return out.view(xy.shape[:-1])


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


# ---------------------------------------------------------------------------------------------- bootstrap
def _unit_groups(units: Sequence) -> list[torch.Tensor]:
    order: dict = {}
    for i, u in enumerate(units):
        order.setdefault(u, []).append(i)
    return [torch.tensor(v) for v in order.values()]


def resample_weights(units: Sequence, n_resamples: int, generator: torch.Generator,
                     level: str = "episode") -> torch.Tensor:
    """[R, E] float64 bootstrap weights (draw counts). ``level="episode"``: episodes resampled with replacement
    (units ignored); ``"unit"``: units resampled with replacement, then episodes within each drawn
    unit (two-stage)."""
    e, r = len(units), int(n_resamples)
    groups = _unit_groups(units) if level == "unit" else [torch.arange(e)]
    w = torch.zeros(r, e, dtype=torch.float64)
    if level == "episode":
        for idx in groups:
            n = idx.numel()
            draw = torch.randint(n, (r, n), generator=generator)
            local = torch.zeros(r, n, dtype=torch.float64).scatter_add_(1, draw, torch.ones(r, n, dtype=torch.float64))
            w[:, idx] = local
        return w
    if level != "unit":
        raise ValueError(f"level must be 'episode' or 'unit', got {level!r}")
    u = len(groups)
    picks = torch.randint(u, (r, u), generator=generator)
    mult = torch.zeros(r, u, dtype=torch.long).scatter_add_(1, picks, torch.ones(r, u, dtype=torch.long))
    for j, idx in enumerate(groups):
        n = idx.numel()
        draw = torch.randint(n, (r, u * n), generator=generator)
        keep = (torch.arange(u * n).unsqueeze(0) < (mult[:, j:j + 1] * n)).to(torch.float64)
        w[:, idx] = torch.zeros(r, n, dtype=torch.float64).scatter_add_(1, draw, keep)
    return w


def weighted_nanmean(values: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """[R]: Σ_e w_e v_e / Σ_e w_e over the episodes with finite v (NaN if none)."""
    v = values.to(torch.float64)
    ok = torch.isfinite(v)
    num = w @ torch.where(ok, v, torch.zeros_like(v))
    den = w @ ok.to(torch.float64)
    return torch.where(den > 0, num / den.clamp_min(1e-300), torch.full_like(num, math.nan))


def bootstrap(stat: Callable[[torch.Tensor], torch.Tensor], units: Sequence, n_resamples: int = 10_000,
              ci: float = 0.95, seed: int = 0, level: str = "episode") -> dict:
    """Percentile bootstrap of a statistic of weighted episodes.

    Args:
        stat: maps weights [R, E] to values [R] (e.g. ``lambda w: weighted_nanmean(v, w)``); it is also called
            with all-ones weights [1, E] for the point estimate.
        units: bootstrap unit of each episode (seed or mouse), length E.
        level: ``"episode"`` (episodes i.i.d.) or ``"unit"`` (two-stage: units, then episodes within); ``"unit"`` with fewer than 2 units
            returns ``None`` bounds.
    Returns:
        {"value", "low", "high", "level", "n_resamples", "ci"} (floats; NaN if undefined).
    """
    e = len(units)
    point = float(stat(torch.ones(1, e, dtype=torch.float64))[0])
    out = {"value": point, "low": None, "high": None, "level": level, "n_resamples": int(n_resamples), "ci": ci}
    if e == 0 or (level == "unit" and len(set(units)) < 2):
        return out
    w = resample_weights(units, n_resamples, torch.Generator().manual_seed(int(seed)), level)
    vals = stat(w)
    vals = vals[torch.isfinite(vals)]
    if vals.numel() == 0:
        return out
    a = (1 - ci) / 2
    q = torch.quantile(vals, torch.tensor([a, 1 - a], dtype=vals.dtype))
    out.update(low=float(q[0]), high=float(q[1]))
    return out


def bootstrap_mean(values: torch.Tensor, units: Sequence, **kw) -> dict:
    """:func:`bootstrap` of the NaN-ignoring mean of per-episode values [E]."""
    v = values.to(torch.float64)
    return bootstrap(lambda w: weighted_nanmean(v, w), units, **kw)


def bootstrap_two(stat: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], units_a: Sequence,
                  units_b: Sequence, n_resamples: int = 10_000, ci: float = 0.95, seed: int = 0,
                  level: str = "episode") -> dict:
    """Bootstrap of a two-population statistic (e.g. visitation overlap), both populations resampled
    independently; ``stat(w_a [R, Ea], w_b [R, Eb]) -> [R]``."""
    ea, eb = len(units_a), len(units_b)
    point = float(stat(torch.ones(1, ea, dtype=torch.float64), torch.ones(1, eb, dtype=torch.float64))[0])
    out = {"value": point, "low": None, "high": None, "level": level, "n_resamples": int(n_resamples), "ci": ci}
    if level == "unit" and (len(set(units_a)) < 2 or len(set(units_b)) < 2):
        return out
    g = torch.Generator().manual_seed(int(seed))
    wa = resample_weights(units_a, n_resamples, g, level)
    wb = resample_weights(units_b, n_resamples, g, level)
    vals = stat(wa, wb)
    vals = vals[torch.isfinite(vals)]
    if vals.numel():
        a = (1 - ci) / 2
        q = torch.quantile(vals, torch.tensor([a, 1 - a], dtype=vals.dtype))
        out.update(low=float(q[0]), high=float(q[1]))
    return out


def weighted_occupancy(counts: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """[R, F]: occupancy distributions of bootstrap-weighted episodes (``w`` [R, E], ``counts`` [E, F])."""
    tot = w @ counts
    return tot / tot.sum(-1, keepdim=True).clamp_min(1e-300)


def weighted_space_explored(counts: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """[R]: pooled space explored of bootstrap-weighted episodes."""
    return ((w @ (counts > 0).to(torch.float64)) > 0).to(torch.float64).mean(-1)
