"""The batched BotEvade simulator: N arenas advanced together by one tensor program (no loop over envs).

Each env step runs ``substeps`` model steps of ``DT`` = 0.025 s. One model step does, in the original's order
(cellworld_game ``Model.step`` then ``BotEvade.__update_state__``):

1. **move** both bodies with the controls of the previous model step: turn by ``turn·DT`` degrees, then advance
   ``fwd·DT`` along the new heading. A pose whose body polygon leaves the arena is rejected; the original then
   tries the rotation alone, then the translation alone, else keeps the old pose. Occluded cells never block
   motion (unless ``collisions="pymunk"``).
2. **navigate** each body: accept a pending destination when the 10-step wait has run out (and re-plan),
   re-plan from the current cell every model step once 10 steps have passed since acceptance, pop the next
   waypoint when within 0.01, then set the controls: ``turn = max_turn·e`` (e = heading error in degrees),
   ``fwd = max_fwd / ((e/8)² + 1) · max(d/0.2, 1)`` with d the distance to the waypoint (the ``max`` quirk).
3. **predator and puff** (only while the puff cool-down is 0): update the predator–prey distance and the
   visibility flag; if visible, puff when within the capture radius (cool-down 0.5 s) and request the prey's
   cell as the robot's destination; if the robot has no path left, request a uniformly random free cell.
4. the cool-down runs down; the goal ends the episode when the prey is within 0.1 of (1, 0.5).

State lives in ``self.state`` (a dict of [N, …] tensors, keys documented in ``STATE_KEYS``).

Two implementations of ``step`` and ``reset`` with the same semantics: the torch tensor program below (any
device, every option) and, on CPU, the fused C kernel of :mod:`cellworld.kernel` (one call per env step for all
envs and substeps, in place on the state tensors), chosen by the ``backend`` option.
"""
from __future__ import annotations

import math
import warnings

import torch

from . import geometry as geo
from .config import BotEvadeConfig
from .constants import (DEST_WAIT, DT, ENV_STEP_S, GOAL_XY, MOUSE_BODY,  # noqa: F401  (re-exported)
                        PREDATOR_SPAWN_HEADING, ROBOT_BODY, START_POSE, WAYPOINT_THRESHOLD, _DEG, _RAD)
from .rng import PythonRNG, counter_keys, counter_uniform
from .world import World


#: simulator state: per-body keys carry the prefix ``prey_`` or ``pred_``; cells are world cell ids, -1 = none
STATE_KEYS = {
    "xy": "[N, 2] position (arena units)",
    "heading": "[N] heading in degrees, unwrapped",
    "fwd / turn": "[N] controls for the next model step (units/s, deg/s)",
    "dest / pending": "[N] accepted / requested destination cell",
    "dest_wait / plan_wait": "[N] model steps until a new destination may be accepted / the plan is refreshed",
    "plan_src / plan_dst / wp": "[N] current plan: waypoints = world.waypoints[plan_src, plan_dst, wp:]",
    "cooldown": "[N] puff cool-down remaining (s)",
    "visible": "[N] predator visible to the prey (frozen during the cool-down)",
    "pp_dist": "[N] predator–prey distance (frozen during the cool-down)",
    "puffed": "[N] a puff happened during the current env step",
    "puff_count": "[N] puffs this episode",
    "finished": "[N] goal reached (the model stops)",
    "captured": "[N] captured with capture_ends_episode",
    "steps": "[N] env steps this episode",
    "clock": "[N] float64 model time (s), never reset (the original's drifting clock)",
    "rng_key / rng_counter": "[N] int64 per-env random stream (counter RNG)",
}


def _normalize(h: torch.Tensor) -> torch.Tensor:
    """The original's ``normalize_direction`` (while-loops to [-180, 180]) in closed form."""
    up = torch.ceil((-180.0 - h) / 360.0).clamp_min(0)
    down = torch.ceil((h - 180.0) / 360.0).clamp_min(0)
    return h + 360.0 * up - 360.0 * down


def _sel(mask: torch.Tensor | None, new: torch.Tensor, old: torch.Tensor) -> torch.Tensor:
    """``new`` where ``mask`` [N] (None: everywhere), else ``old``."""
    if mask is None:
        return new
    return torch.where(mask.view(-1, *([1] * (new.dim() - 1))), new, old)


def _and(mask: torch.Tensor | None, cond: torch.Tensor) -> torch.Tensor:
    return cond if mask is None else mask & cond


def heading_error(heading: torch.Tensor, bearing: torch.Tensor) -> torch.Tensor:
    """``direction_difference(heading, bearing)`` of the original, in degrees within [-180, 180]; ``bearing``
    comes from atan2, so it is already normalised."""
    d = bearing - _normalize(heading)
    d = torch.where(d > 180.0, d - 360.0, d)
    return torch.where(d < -180.0, d + 360.0, d)


def body_vertices(xy: torch.Tensor, heading_deg: torch.Tensor, body: torch.Tensor) -> torch.Tensor:
    """Body polygon [N, V, 2] of bodies at ``xy`` [N, 2] rotated by ``heading_deg`` [N] (shape ``body`` [V, 2])."""
    a = heading_deg * _DEG
    c, s = torch.cos(a).unsqueeze(-1), torch.sin(a).unsqueeze(-1)
    bx, by = body[:, 0], body[:, 1]
    return torch.stack([xy[:, :1] + bx * c - by * s, xy[:, 1:] + bx * s + by * c], -1)


class BotEvadeEngine:
    """Batched simulator. ``reset(mask)`` and ``step(dest_cells)`` replace ``self.state`` (a dict of [N, …]
    tensors). Every model-step method is a pure function of the state dict, so with ``compile=True`` the model
    step runs through ``torch.compile`` (inductor): that pays off for small batches (fewer, fused kernels), costs
    tens of seconds of compilation on first use, and needs ``rng="counter"`` and no pymunk collider.

    With the C backend (``self.kernel`` not None, see ``config.backend``) ``step`` and ``reset`` run the fused
    kernel in place on the state tensors instead; the torch helpers (``snap``, ``predator_visible``, …) still
    work on the same state."""

    def __init__(self, config: BotEvadeConfig, num_envs: int, device="cpu", dtype=torch.float64,
                 compile: bool = False):
        self.cfg = config
        self.n = int(num_envs)
        self.device = torch.device(device)
        self.dtype = dtype
        self.world = World.load(config.world, self.device)
        self.python_rng = PythonRNG(self.n, self.device) if config.rng == "python" else None
        f = dict(dtype=dtype, device=self.device)
        self.mouse_body = torch.tensor(MOUSE_BODY, **f)
        self.robot_body = torch.tensor(ROBOT_BODY, **f)
        self.goal = torch.tensor(GOAL_XY, **f)
        self.start_xy = torch.tensor(START_POSE[:2], **f)
        self.centres = self.world.centres.to(dtype)
        self.occluder_centres = self.world.occluder_centres.to(dtype)
        self.limits = {"prey": (config.prey_speed, config.prey_turn_speed),
                       "pred": (config.prey_speed * config.predator_speed_ratio,
                                config.prey_turn_speed * config.predator_turn_ratio)}
        self.collider = None
        if config.collisions == "pymunk":
            from .collisions import PymunkCollider
            self.collider = PymunkCollider(self.world, self.n, self.mouse_body, self.robot_body)
        self._original_visibility = None
        if config.visibility == "original":
            from .visibility_original import OriginalVisibility
            self._original_visibility = OriginalVisibility(self.world.occluder_centres, self.device)
        # an occluder farther than this from the segment prey -> robot centre cannot block any body vertex
        self._reach = geo.CELL_RADIUS + max(math.hypot(x, y) for x, y in ROBOT_BODY) + 1e-9
        self.compiled = bool(compile)
        self._model_step_fn = self._model_step
        if self.compiled:
            if self.python_rng is not None or self.collider is not None:
                raise ValueError("compile=True needs rng='counter' and collisions='none' (pure tensor code)")
            self._model_step_fn = torch.compile(self._model_step, dynamic=False)
        self.kernel = self._make_kernel()
        self.backend = "torch" if self.kernel is None else "c"
        self.state = self._initial_state()
        self.seed(0)
        self.reset(torch.ones(self.n, dtype=torch.bool, device=self.device))

    def _make_kernel(self):
        """The C kernel for ``config.backend`` "c" / "auto" (None: use the torch engine)."""
        from .kernel import CKernel, KernelUnavailable, unsupported_reason
        choice = self.cfg.backend
        if choice == "torch":
            return None
        reason = unsupported_reason(self.cfg, self.device, self.dtype)
        if reason is None and self.compiled:
            reason = "compile=True asks for the torch.compile'd torch engine"
        if reason is not None:
            if choice == "c":
                raise ValueError(f"backend='c' is not available: {reason}; use backend='auto' or 'torch'")
            return None
        try:
            return CKernel(self)
        except KernelUnavailable as err:
            if choice == "c":
                raise
            _warn_once(f"the fused C kernel is unavailable, using the slower torch engine: {err}")
            return None

    # ------------------------------------------------------------------ state
    def _initial_state(self) -> dict:
        n, f = self.n, dict(dtype=self.dtype, device=self.device)
        i = dict(dtype=torch.long, device=self.device)
        b = dict(dtype=torch.bool, device=self.device)
        s = {}
        for body in ("prey", "pred"):
            s[f"{body}_xy"] = torch.zeros(n, 2, **f)
            for k in ("heading", "fwd", "turn"):
                s[f"{body}_{k}"] = torch.zeros(n, **f)
            for k in ("dest", "pending", "plan_src", "plan_dst"):
                s[f"{body}_{k}"] = torch.full((n,), -1, **i)
            for k in ("dest_wait", "plan_wait", "wp"):
                s[f"{body}_{k}"] = torch.zeros(n, **i)
        s.update(cooldown=torch.zeros(n, **f), pp_dist=torch.ones(n, **f),
                 clock=torch.zeros(n, dtype=torch.float64, device=self.device),
                 visible=torch.zeros(n, **b), puffed=torch.zeros(n, **b), finished=torch.zeros(n, **b),
                 captured=torch.zeros(n, **b), puff_count=torch.zeros(n, **i), steps=torch.zeros(n, **i),
                 rng_key=torch.zeros(n, **i), rng_counter=torch.zeros(n, **i))
        return s

    def seed(self, seed: int, index: torch.Tensor | None = None) -> None:
        """Seed the random streams of envs ``index`` (default: all); env i of seed s always gets the same stream."""
        idx = torch.arange(self.n, device=self.device) if index is None else index
        if self.python_rng is not None:
            self.python_rng.seed(seed, idx)
        self.state["rng_key"][idx] = counter_keys(seed, idx)
        self.state["rng_counter"][idx] = 0

    def state_dict(self) -> dict:
        sd = {"state": {k: v.clone() for k, v in self.state.items()}}
        if self.python_rng is not None:
            sd["python_rng"] = self.python_rng.state_dict()
        return sd

    def load_state_dict(self, sd: dict) -> None:
        self.state = {k: v.clone().to(self.device) for k, v in sd["state"].items()}
        if self.python_rng is not None and "python_rng" in sd:
            self.python_rng.load_state_dict(sd["python_rng"])
        if self.collider is not None:
            self.collider.sync(self.state)

    # ------------------------------------------------------------------ helpers
    def snap(self, xy: torch.Tensor) -> torch.Tensor:
        return self.world.snap(xy, exact=self.cfg.snapping == "exact")

    def _uniform(self, s: dict, mask: torch.Tensor) -> torch.Tensor:
        if self.python_rng is not None:
            return self.python_rng.uniform(mask, self.dtype)
        u, s["rng_counter"] = counter_uniform(s["rng_key"], s["rng_counter"], mask, self.dtype)
        return u

    def _randint(self, s: dict, high, mask: torch.Tensor) -> torch.Tensor:
        """Uniform integers in [0, high) (``high`` int or [N]); the python backend replays ``random.choice``."""
        if self.python_rng is not None:
            return self.python_rng.randint(high, mask)
        u = self._uniform(s, mask)
        high = torch.as_tensor(high, device=self.device)
        return torch.minimum((u * high).long(), (high - 1).clamp_min(0))

    def _waypoint(self, s: dict, body: str):
        """(has_waypoint [N], waypoint xy [N, 2]) of a body's current plan."""
        w = self.world
        src, dst, k = s[f"{body}_plan_src"], s[f"{body}_plan_dst"], s[f"{body}_wp"]
        src_c, dst_c = src.clamp_min(0), dst.clamp_min(0)
        has = (src >= 0) & (k < w.waypoint_count[src_c, dst_c])
        cell = w.waypoints[src_c, dst_c, k.clamp(max=w.waypoints.shape[-1] - 1)]
        return has, self.centres[cell.clamp_min(0)]

    def predator_visible(self, prey_xy, pred_xy, pred_heading, prey_heading) -> torch.Tensor:
        """Predator visible to the prey [N]: some robot body vertex is in line of sight of the prey centre (and,
        with ``fov_deg`` < 360, inside the prey's view cone).

        Exact test, made cheap in two stages: the occluders that can block a segment from the prey's cell to the
        robot's cell come from a precomputed table (``world.los_candidates``); of those, only the ones within
        ``CELL_RADIUS + BODY_REACH`` of the segment prey → robot centre can block a prey → vertex segment, and only
        those get the exact segment-versus-hexagon test."""
        verts = body_vertices(pred_xy, pred_heading, self.robot_body)  # [N, 6, 2]
        if self._original_visibility is not None:
            return self._original_visibility.visible(prey_xy, verts)
        if self.cfg.visibility == "cell_table":
            seen = self.world.visibility[self.snap(prey_xy), self.snap(pred_xy)].unsqueeze(-1).expand(-1, 6)
        else:
            cand = self.world.los_candidates[self.world.cell_of(prey_xy), self.world.cell_of(pred_xy)]  # [N, K]
            occ = self.occluder_centres[cand.clamp_min(0)]  # [N, K, 2]
            near = geo.point_segment_distance(occ, prey_xy.unsqueeze(1), pred_xy.unsqueeze(1)) <= self._reach
            near &= cand >= 0
            if self.compiled:  # dense over the padded candidates: static shapes
                hit = geo.segments_hit_cells(prey_xy.view(-1, 1, 1, 2), verts.unsqueeze(1), occ.unsqueeze(2))
                seen = ~(hit & near.unsqueeze(-1)).any(1)
            else:  # only the candidates near the segment
                env, slot = torch.nonzero(near, as_tuple=True)
                hit = geo.segments_hit_cells(prey_xy[env].unsqueeze(1), verts[env], occ[env, slot].unsqueeze(1))
                blocked = torch.zeros(self.n, 6, dtype=torch.long, device=self.device).index_add_(0, env, hit.long())
                seen = blocked == 0
        if self.cfg.fov_deg < 360:
            d = verts - prey_xy.unsqueeze(1)
            bearing = torch.atan2(d[..., 1], d[..., 0]) * _RAD
            seen = seen & (heading_error(prey_heading.unsqueeze(1), bearing).abs() <= self.cfg.fov_deg / 2)
        return seen.any(-1)

    # ------------------------------------------------------------------ model step parts
    def _move(self, s: dict, body: str, active: torch.Tensor | None, shape: torch.Tensor) -> None:
        xy, h = s[f"{body}_xy"], s[f"{body}_heading"]
        dist = s[f"{body}_fwd"] * DT
        new_h = h + s[f"{body}_turn"] * DT
        a_new = new_h * _DEG
        full = xy + dist.unsqueeze(-1) * torch.stack([torch.cos(a_new), torch.sin(a_new)], -1)
        ok = geo.point_in_arena(body_vertices(full, new_h, shape)).all(-1)
        new_xy, new_h_out = full, new_h
        if self.compiled or not bool(ok.all()):
            # the original's fall-backs where the full move leaves the arena: rotation only, then translation
            # only, else no move
            a_old = h * _DEG
            shift = xy + dist.unsqueeze(-1) * torch.stack([torch.cos(a_old), torch.sin(a_old)], -1)
            ok_rot = geo.point_in_arena(body_vertices(xy, new_h, shape)).all(-1)
            ok_shift = geo.point_in_arena(body_vertices(shift, h, shape)).all(-1)
            use_rot, use_shift = ~ok & ok_rot, ~ok & ~ok_rot & ok_shift
            stuck = ~ok & ~ok_rot & ~ok_shift
            new_xy = torch.where((use_rot | stuck).unsqueeze(-1), xy, torch.where(use_shift.unsqueeze(-1), shift, full))
            new_h_out = torch.where(use_shift | stuck, h, new_h)
        s[f"{body}_xy"] = _sel(active, new_xy, xy)
        s[f"{body}_heading"] = _sel(active, new_h_out, h)

    def _navigate(self, s: dict, body: str, active: torch.Tensor | None, cell: torch.Tensor) -> None:
        """Navigation of one body; ``cell`` [N] is the free cell nearest to it (the path source)."""
        p = f"{body}_"
        accept = _and(active, (s[p + "pending"] >= 0) & (s[p + "dest_wait"] == 0))
        s[p + "dest"] = torch.where(accept, s[p + "pending"], s[p + "dest"])
        s[p + "pending"] = s[p + "pending"].masked_fill(accept, -1)
        wait_d = s[p + "dest_wait"].masked_fill(accept, DEST_WAIT)
        wait_p = s[p + "plan_wait"].masked_fill(accept, DEST_WAIT)
        replan = accept | _and(active, (s[p + "dest"] >= 0) & (wait_p == 0))
        s[p + "plan_src"] = torch.where(replan, cell, s[p + "plan_src"])
        s[p + "plan_dst"] = torch.where(replan, s[p + "dest"], s[p + "plan_dst"])
        s[p + "dest_wait"] = _sel(active, (wait_d - 1).clamp_min(0), wait_d)
        s[p + "plan_wait"] = _sel(active, (wait_p - 1).clamp_min(0), wait_p)
        wp_k = s[p + "wp"].masked_fill(replan, 0)
        xy = s[p + "xy"]
        s[p + "wp"] = wp_k
        has, wp = self._waypoint(s, body)
        d = wp - xy
        pop = _and(active, has & (torch.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) < WAYPOINT_THRESHOLD))
        s[p + "wp"] = wp_k + pop.long()
        has, wp = self._waypoint(s, body)
        d = wp - xy
        dist = torch.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
        err = heading_error(s[p + "heading"], torch.atan2(d[:, 1], d[:, 0]) * _RAD)
        speed, turn = self.limits[body]
        factor = dist / 0.2
        factor = factor.clamp_min(1.0) if self.cfg.speed_law == "original" else factor.clamp_max(1.0)
        e8 = err / 8
        fwd = (speed * factor / (e8 * e8 + 1)).masked_fill(~has, 0.0)
        trn = (turn * err).masked_fill(~has, 0.0)
        s[p + "fwd"] = _sel(active, fwd, s[p + "fwd"])
        s[p + "turn"] = _sel(active, trn, s[p + "turn"])

    def _random_destination(self, s: dict, mask: torch.Tensor) -> torch.Tensor:
        w = self.world
        if self.cfg.predator_wander == "uniform":
            return w.free_ids[self._randint(s, w.num_free, mask)]
        # paper text: only free cells not visible from the robot's current cell
        allowed = ~w.visibility[self.snap(s["pred_xy"])][:, w.free_ids]  # [N, F]
        count = allowed.sum(-1)
        none = count == 0
        allowed = allowed | none.unsqueeze(-1)
        count = torch.where(none, w.num_free, count)
        k = self._randint(s, count, mask)
        pos = (allowed.long().cumsum(-1) <= k.unsqueeze(-1)).sum(-1)
        return w.free_ids[pos.clamp(max=w.num_free - 1)]

    def _update(self, s: dict, active: torch.Tensor | None, dt: float, prey_cell=None) -> None:
        """``__update_state__``: predator logic (while the cool-down is 0), cool-down, goal."""
        cfg = self.cfg
        if cfg.predator:
            live = _and(active, s["cooldown"] <= 0)
            d = s["prey_xy"] - s["pred_xy"]
            dist = torch.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
            s["pp_dist"] = torch.where(live, dist, s["pp_dist"])
            vis = self.predator_visible(s["prey_xy"], s["pred_xy"], s["pred_heading"], s["prey_heading"])
            s["visible"] = torch.where(live, vis, s["visible"])
            seen = live & vis
            puff = (seen if cfg.capture_requires_visibility else live) & (dist <= cfg.capture_radius)
            s["puffed"] = s["puffed"] | puff
            s["puff_count"] = s["puff_count"] + puff.long()
            s["cooldown"] = s["cooldown"].masked_fill(puff, cfg.cooldown_s)
            if cfg.capture_ends_episode:
                s["captured"] = s["captured"] | puff
            prey_cell = self.snap(s["prey_xy"]) if prey_cell is None else prey_cell
            s["pred_pending"] = torch.where(seen, prey_cell, s["pred_pending"])
            has, _ = self._waypoint(s, "pred")
            wander = live & ~has
            if self.compiled or self.python_rng is not None or bool(wander.any()):
                s["pred_pending"] = torch.where(wander, self._random_destination(s, wander), s["pred_pending"])
        cd = s["cooldown"]
        s["cooldown"] = _sel(active, torch.where(dt < cd, cd - dt, torch.zeros_like(cd)), cd)
        g = s["prey_xy"] - self.goal
        reached = _and(active, torch.sqrt(g[:, 0] * g[:, 0] + g[:, 1] * g[:, 1]) <= cfg.goal_radius)
        s["finished"] = s["finished"] | reached

    def _model_step(self, state: dict, active: torch.Tensor | None) -> dict:
        """One 0.025 s model step of the envs in ``active`` (None: all); returns the new state dict."""
        s = dict(state)
        if self.collider is not None:
            self.collider.move(s, torch.ones(self.n, dtype=torch.bool, device=self.device) if active is None
                               else active, DT, with_predator=self.cfg.predator)
        else:
            if self.cfg.predator:
                self._move(s, "pred", active, self.robot_body)
            self._move(s, "prey", active, self.mouse_body)
        prey_cell = self.snap(s["prey_xy"])
        if self.cfg.predator:
            self._navigate(s, "pred", active, self.snap(s["pred_xy"]))
        self._navigate(s, "prey", active, prey_cell)
        s["clock"] = _sel(active, s["clock"] + DT, s["clock"])
        self._update(s, active, DT, prey_cell)
        return s

    # ------------------------------------------------------------------ public API
    def stopped(self) -> torch.Tensor:
        """Envs whose model has stopped: goal reached (or captured with ``capture_ends_episode``)."""
        return self.state["finished"] | self.state["captured"]

    def reset(self, mask: torch.Tensor) -> None:
        """Reset the envs in ``mask`` [N] bool to the start of an episode."""
        if self.kernel is not None:
            self.kernel.reset(self.state, mask)
            return
        s, cfg, w = dict(self.state), self.cfg, self.world
        m1 = mask.unsqueeze(-1)
        s["prey_xy"] = torch.where(m1, self.start_xy, s["prey_xy"])
        s["prey_heading"] = torch.where(mask, START_POSE[2], s["prey_heading"])
        spawn = w.spawn_ids[self._randint(s, w.spawn_ids.numel(), mask)]
        s["pred_xy"] = torch.where(m1, self.centres[spawn], s["pred_xy"])
        s["pred_heading"] = torch.where(mask, PREDATOR_SPAWN_HEADING, s["pred_heading"])
        for body in ("prey", "pred"):
            # the original's reset clears destination and path only; pending requests, waits and the last
            # controls carry over into the new episode unless carry_controls_across_reset is off
            cleared = ("dest", "plan_src", "plan_dst") + (() if cfg.carry_controls_across_reset else ("pending",))
            for k in cleared:
                s[f"{body}_{k}"] = torch.where(mask, -1, s[f"{body}_{k}"])
            zeroed = ("wp",) + (() if cfg.carry_controls_across_reset else ("dest_wait", "plan_wait", "fwd", "turn"))
            for k in zeroed:
                s[f"{body}_{k}"] = torch.where(mask, 0, s[f"{body}_{k}"])
        if not cfg.carry_cooldown_across_reset:
            s["cooldown"] = torch.where(mask, 0.0, s["cooldown"])
        for k in ("puffed", "finished", "captured", "visible"):
            s[k] = s[k] & ~mask
        for k in ("puff_count", "steps"):
            s[k] = torch.where(mask, 0, s[k])
        s["pp_dist"] = torch.where(mask, 1.0, s["pp_dist"])
        if self.collider is not None:
            self.collider.sync(s, mask)
        self._update(s, mask, 0.0)
        s["finished"] = s["finished"] & ~mask  # the start is never at the goal
        self.state = s

    def wait_target(self, stay: torch.Tensor) -> torch.Tensor:
        """Destination of a "wait" action: the prey position plus U(−j, j) jitter per axis, clipped to [0, 1]²."""
        s = self.state
        j = self.cfg.wait_jitter
        jitter = torch.stack([self._uniform(s, stay), self._uniform(s, stay)], -1)
        return (s["prey_xy"] + (2 * jitter - 1) * j).clamp(0, 1)

    def step(self, dest: torch.Tensor) -> None:
        """Advance all envs by one env step; ``dest`` [N] long are the prey's requested destination cells."""
        if self.kernel is not None:
            self.kernel.step(self.state, dest.to(torch.long).reshape(self.n), "cells")
            return
        s = dict(self.state)
        s["puffed"] = torch.zeros_like(s["puffed"])
        s["prey_pending"] = dest
        stopped = s["finished"] | s["captured"]
        if self.cfg.substeps == "drift":
            end = s["clock"] + ENV_STEP_S
            for _ in range(12):
                active = ~stopped & (s["clock"] < end)
                if not bool(active.any()):
                    break
                s = self._model_step_fn(s, active)
                stopped = s["finished"] | s["captured"]
        else:
            for _ in range(int(self.cfg.substeps)):
                # all envs running (the common case) skips the masking
                s = self._model_step_fn(s, ~stopped if bool(stopped.any()) else None)
                stopped = s["finished"] | s["captured"]
        s["steps"] = s["steps"] + 1
        self.state = s


_WARNED: set = set()


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)
