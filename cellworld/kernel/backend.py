"""``CKernel``: the fused C env step (``botevade.c``) bound to one :class:`~cellworld.engine.BotEvadeEngine`.

The kernel reproduces the torch engine's default-mode semantics for the options in :data:`UNSUPPORTED`'s
complement: one call advances all N envs by a full env step (action → destination, every model step, step
counter) and writes the env's output tensors, operating in place on the engine's state tensors. It is a CPU fast
path only; other devices always use the torch engine.

The ctypes structures below mirror the C structs field by field (every field 8 bytes, so no padding); the C
library reports its struct sizes at load time and a mismatch refuses to load.
"""
from __future__ import annotations

import ctypes
import math

import torch

from .. import constants as E
from .. import geometry as geo
from ..config import BotEvadeConfig
from .build import KernelUnavailable, load

#: option values the kernel does not implement (they need the torch engine)
UNSUPPORTED = {"visibility": ("original",), "collisions": ("pymunk",), "rng": ("python",)}
_MAX_NEAR = 64  # candidate occluders per cell pair the kernel can hold (21_05 needs 16)

_I, _D, _P = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class _Params(ctypes.Structure):
    _fields_ = ([(k, _I) for k in (
        "n", "num_cells", "num_free", "num_spawn", "wp_width", "cand_width", "lookup",
        "predator", "substeps", "speed_law_min", "snapping_exact", "visibility_cell_table", "wander_hidden",
        "capture_requires_visibility", "capture_ends_episode", "carry_controls", "carry_cooldown", "fixed_length",
        "obs_full11", "wait_action", "invalid_clip", "max_steps", "mouse_vertices", "robot_vertices")]
        + [(k, _D) for k in (
            "dt", "env_step_s", "deg", "rad", "deg2rad_obs", "waypoint_threshold", "dest_wait", "prey_speed",
            "prey_turn", "pred_speed", "pred_turn", "capture_radius", "cooldown_s", "goal_radius", "goal_x", "goal_y",
            "fov_half", "fov_on", "wait_jitter", "reward_puff", "reward_goal", "start_x", "start_y", "start_heading",
            "pred_spawn_heading", "arena_apothem", "half_sqrt3", "reach", "hex_radius", "hex_apothem")]
        + [("normals", _D * 6), ("vertex_dirs", _D * 6), ("mouse_body", _D * 16), ("robot_body", _D * 16)])


_TABLES = ("centres", "free_centres", "occluder_centres", "free_ids", "spawn_ids", "waypoints", "waypoint_count",
           "los_candidates", "snap_free", "snap_any", "visibility")
_BODY_KEYS = ("xy", "heading", "fwd", "turn", "dest", "pending", "dest_wait", "plan_wait", "plan_src", "plan_dst", "wp")
#: engine state keys in the order of the C ``State`` struct
STATE_ORDER = ([f"prey_{k}" for k in _BODY_KEYS] + [f"pred_{k}" for k in _BODY_KEYS]
               + ["cooldown", "pp_dist", "clock", "visible", "puffed", "finished", "captured", "puff_count", "steps",
                  "rng_key", "rng_counter"])
#: env output keys in the order of the C ``Outputs`` struct
OUTPUT_ORDER = ("observation", "prey_pose", "predator_pose", "cost", "reward", "predator_visible", "puffed",
                "goal_reached", "success", "terminated", "truncated", "done", "puff_count")


class _Tables(ctypes.Structure):
    _fields_ = [(k, _P) for k in _TABLES]


class _State(ctypes.Structure):
    _fields_ = [(k, _P) for k in STATE_ORDER]


class _Outputs(ctypes.Structure):
    _fields_ = [(k, _P) for k in OUTPUT_ORDER]


_ACTION_CELLS, _ACTION_DISCRETE, _ACTION_F32, _ACTION_F64 = 0, 1, 2, 3
_ERR_NAN, _ERR_RANGE = 1, 2


def unsupported_reason(config: BotEvadeConfig, device, dtype) -> str | None:
    """Why the C kernel cannot run this configuration (None: it can)."""
    if torch.device(device).type != "cpu":
        return f"the C kernel is a CPU fast path (device {device})"
    if dtype != torch.float64:
        return f"the C kernel computes in float64 only (dtype {dtype})"
    for name, values in UNSUPPORTED.items():
        if getattr(config, name) in values:
            return f"the C kernel does not implement {name}={getattr(config, name)!r}"
    return None


_TABLE_CACHE: dict = {}


def kernel_tables(world) -> dict:
    """The world tables in the kernel's layout (contiguous float64 centres, int32 ids and tables, uint8
    visibility), built once per world object and shared by all kernels of a process (about 18 MiB for 21_05)."""
    key = id(world)
    cached = _TABLE_CACHE.get(key)
    if cached is not None and cached[0] is world:
        return cached[1]
    i32, f64 = torch.int32, torch.float64
    tables = {
        "centres": world.centres.to(f64).contiguous(),
        "free_centres": world.centres[world.free_ids].to(f64).contiguous(),
        "occluder_centres": world.occluder_centres.to(f64).reshape(-1, 2).contiguous(),
        "free_ids": world.free_ids.to(i32).contiguous(),
        "spawn_ids": world.spawn_ids.to(i32).contiguous(),
        "waypoints": world.waypoints.to(i32).contiguous(),
        "waypoint_count": world.waypoint_count.to(i32).contiguous(),
        "los_candidates": world.los_candidates.to(i32).contiguous(),
        "snap_free": world.snap_free.to(i32).contiguous(),
        "snap_any": world.snap_any.to(i32).contiguous(),
        "visibility": world.visibility.to(torch.uint8).contiguous(),
    }
    _TABLE_CACHE[key] = (world, tables)  # the world is kept alive with its entry, so its id is never reused
    return tables


def _library():
    lib = load()
    sizes = (_I * 4)()
    lib.be_sizes(sizes)
    expect = [ctypes.sizeof(c) for c in (_Params, _Tables, _State, _Outputs)]
    if list(sizes) != expect:
        raise KernelUnavailable(f"kernel struct sizes {list(sizes)} differ from the ctypes mirrors {expect}")
    for fn in (lib.be_step, lib.be_reset):
        fn.restype = _I
    lib.be_step.argtypes = [_P, _P, _P, _P, _I, _P, _I]
    lib.be_reset.argtypes = [_P, _P, _P, _P, _P, _I]
    return lib


class CKernel:
    """The fused env step for one engine (its config, world and state tensors). Raises
    :class:`KernelUnavailable` when the library cannot be built, ``ValueError`` for unsupported options."""

    def __init__(self, engine):
        reason = unsupported_reason(engine.cfg, engine.device, engine.dtype)
        if reason:
            raise ValueError(reason)
        self.lib = _library()
        self.engine = engine
        self._make_tables()
        self._make_params()
        self._bound: list | None = None
        self._state_struct = _State()

    # ------------------------------------------------------------------ set-up
    def _make_tables(self) -> None:
        w = self.engine.world
        if w.los_candidates.shape[-1] > _MAX_NEAR:
            raise ValueError(f"world {w.name} has {w.los_candidates.shape[-1]} line-of-sight candidates per cell "
                             f"pair; the C kernel holds at most {_MAX_NEAR}")
        self._tables = kernel_tables(w)  # kept alive here: the struct holds raw pointers
        self._tables_struct = _Tables(**{k: v.data_ptr() for k, v in self._tables.items()})

    def _make_params(self) -> None:
        eng, cfg, w = self.engine, self.engine.cfg, self.engine.world
        p = _Params()
        p.n, p.num_cells, p.num_free, p.num_spawn = eng.n, w.num_cells, w.num_free, w.spawn_ids.numel()
        p.wp_width, p.cand_width, p.lookup = w.waypoints.shape[-1], w.los_candidates.shape[-1], w.snap_free.shape[0]
        p.predator = int(cfg.predator)
        p.substeps = 0 if cfg.substeps == "drift" else int(cfg.substeps)
        p.speed_law_min = int(cfg.speed_law == "min")
        p.snapping_exact = int(cfg.snapping == "exact")
        p.visibility_cell_table = int(cfg.visibility == "cell_table")
        p.wander_hidden = int(cfg.predator_wander == "hidden_from_robot")
        p.capture_requires_visibility = int(cfg.capture_requires_visibility)
        p.capture_ends_episode = int(cfg.capture_ends_episode)
        p.carry_controls = int(cfg.carry_controls_across_reset)
        p.carry_cooldown = int(cfg.carry_cooldown_across_reset)
        p.fixed_length = int(cfg.episode_mode == "fixed_length")
        p.obs_full11 = int(cfg.observation == "full11")
        p.wait_action = int(cfg.wait_action)
        p.invalid_clip = int(cfg.invalid_action == "clip")
        p.max_steps = int(cfg.max_steps)
        p.dt, p.env_step_s, p.deg, p.rad = E.DT, E.ENV_STEP_S, E._DEG, E._RAD
        # torch.deg2rad multiplies by its own constant (pi/180 rounded once); use exactly that one
        p.deg2rad_obs = torch.deg2rad(torch.ones((), dtype=torch.float64)).item()
        p.waypoint_threshold, p.dest_wait = E.WAYPOINT_THRESHOLD, float(E.DEST_WAIT)
        (p.prey_speed, p.prey_turn), (p.pred_speed, p.pred_turn) = eng.limits["prey"], eng.limits["pred"]
        p.capture_radius, p.cooldown_s, p.goal_radius = cfg.capture_radius, cfg.cooldown_s, cfg.goal_radius
        p.goal_x, p.goal_y = E.GOAL_XY
        p.fov_on, p.fov_half = float(cfg.fov_deg < 360), cfg.fov_deg / 2
        p.wait_jitter, p.reward_puff, p.reward_goal = cfg.wait_jitter, cfg.reward_puff, cfg.reward_goal
        p.start_x, p.start_y, p.start_heading = E.START_POSE
        p.pred_spawn_heading = E.PREDATOR_SPAWN_HEADING
        # geometry constants computed exactly as geometry.py does
        p.arena_apothem, p.half_sqrt3 = geo.ARENA_APOTHEM, 0.5 * geo._SQRT3
        p.reach = eng._reach
        p.hex_radius = geo.CELL_RADIUS + geo._TOUCH
        p.hex_apothem = p.hex_radius * geo._SQRT3 / 2
        p.normals[:] = [c for xy in geo._CELL_NORMALS for c in xy]
        p.vertex_dirs[:] = [c for xy in geo._CELL_VERTEX_DIRS for c in xy]
        for name, body in (("mouse", E.MOUSE_BODY), ("robot", E.ROBOT_BODY)):
            if len(body) > 8:
                raise ValueError(f"the C kernel holds body polygons of at most 8 vertices ({name}: {len(body)})")
            flat = [c for xy in body for c in xy]
            getattr(p, f"{name}_body")[:len(flat)] = flat
            setattr(p, f"{name}_vertices", len(body))
        assert math.isclose(p.hex_apothem, geo.CELL_APOTHEM, rel_tol=1e-9)
        self._params = p

    def _state_pointer(self, state: dict):
        """The C ``State`` for the engine's current state tensors (rebuilt only when a tensor was replaced)."""
        tensors = [state[k] for k in STATE_ORDER]
        bound = self._bound
        if bound is None or any(a is not b for a, b in zip(tensors, bound)):
            init = self.engine._initial_state()  # the layout the kernel expects
            for j, (k, t) in enumerate(zip(STATE_ORDER, tensors)):
                want = init[k]
                if t.dtype != want.dtype or t.shape != want.shape or t.device.type != "cpu":
                    raise ValueError(f"engine state {k!r} must be a CPU {want.dtype} tensor of shape "
                                     f"{tuple(want.shape)}, got {t.dtype} {tuple(t.shape)} on {t.device}")
                if not t.is_contiguous():  # e.g. loaded from a strided checkpoint: the kernel needs plain arrays
                    tensors[j] = state[k] = t.contiguous()
            for k, t in zip(STATE_ORDER, tensors):
                setattr(self._state_struct, k, t.data_ptr())
            self._bound = tensors
        return ctypes.byref(self._state_struct)

    # ------------------------------------------------------------------ calls
    @staticmethod
    def _outputs(out: dict | None):
        if out is None:
            return None
        return ctypes.byref(_Outputs(**{k: v.data_ptr() for k, v in out.items()}))

    def step(self, state: dict, action: torch.Tensor, kind: str, out: dict | None = None) -> None:
        """One env step of all envs, in place on ``state``. ``kind``: ``"cells"`` (int64 [N] destination cells,
        the engine's ``step`` API), ``"discrete"`` (int64 [N] free-cell indices) or ``"continuous"`` (float32 or
        float64 [N, 2 or 3]). ``out``: output tensors by name (see :data:`OUTPUT_ORDER`) or None. Invalid actions
        raise ``ValueError`` before any state changes (the caller checked shape and dtype)."""
        if kind == "continuous":
            code = _ACTION_F64 if action.dtype == torch.float64 else _ACTION_F32
        else:
            code = _ACTION_CELLS if kind == "cells" else _ACTION_DISCRETE
        action = action.contiguous()
        err = self.lib.be_step(ctypes.byref(self._params), ctypes.byref(self._tables_struct), self._state_pointer(state),
                               action.data_ptr(), code, self._outputs(out), torch.get_num_threads())
        if err == _ERR_NAN:
            raise ValueError("NaN in BotEvade action")
        if err == _ERR_RANGE:
            if kind == "cells":
                raise ValueError(f"destination cells must be in [-1, {self.engine.world.num_cells}), got "
                                 f"{action[(action < -1) | (action >= self.engine.world.num_cells)][:5].tolist()}")
            if kind == "discrete":
                bad = (action < 0) | (action >= self.engine.world.num_free)
                raise ValueError(f"discrete actions must be in [0, {self.engine.world.num_free}), got "
                                 f"{action[bad][:5].tolist()}")
            raise ValueError(f"continuous actions must lie in [0, 1], got min {action.min().item():.4g}, max "
                             f"{action.max().item():.4g} (set invalid_action='clip' to clip them)")

    def reset(self, state: dict, mask: torch.Tensor, out: dict | None = None) -> None:
        """Reset the envs in ``mask`` [N] bool in place, then write the outputs of all envs (if ``out``)."""
        mask = mask.to(torch.bool).contiguous()
        self.lib.be_reset(ctypes.byref(self._params), ctypes.byref(self._tables_struct), self._state_pointer(state),
                          mask.data_ptr(), self._outputs(out), torch.get_num_threads())
