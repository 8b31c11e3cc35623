"""``BotEvadeEnv``: the natively batched TorchRL environment of the cellworld predator–prey arena.

TensorDict keys (batch shape ``[N]``; one env step = 11 × 0.025 s by default):

=====================  =============  ======================================================================
key                    spec           meaning
=====================  =============  ======================================================================
``observation``        [N, 10|11] f32 the paper's 10 fields (default) or the original 11 (``observation``
                                      option): prey x, y, heading (rad, unwrapped); predator x, y, heading
                                      (0 while hidden); prey–goal distance; [predator–prey distance, 11 only];
                                      puffed; puff cool-down remaining (s); finished
``prey_pose``          [N, 3] f32     prey x, y, heading (rad) — for analysis
``predator_pose``      [N, 3] f32     true predator x, y, heading (rad), even when hidden (privileged)
``predator_visible``   [N, 1] bool    line of sight from the prey to the robot body (frozen in the cool-down)
``puffed``             [N, 1] bool    a puff (capture) happened during this step
``goal_reached``       [N, 1] bool    the prey is at the goal
``puff_count``         [N, 1] int64   puffs so far this episode
``success``            [N, 1] bool    goal reached without any puff (the original's ``is_success``)
``cost``               [N, 1] f32     = puffed (safe-RL convention)
``action``             [N, 3] f32     continuous (x, y, wait) in [0, 1]³: destination, or stay if wait > 0.5;
                       [N] int64      discrete: index into the free cells (295 for 21_05)
``reward``             [N, 1] f32     reward_puff · puffed + reward_goal · finished (−1 / +1)
``done`` etc.          [N, 1] bool    terminated = goal reached (or captured with capture_ends_episode);
                                      truncated = ``max_steps`` steps
=====================  =============  ======================================================================
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .config import BotEvadeConfig
from .engine import BotEvadeEngine

#: index of the predator–prey distance, the field the ``full11`` layout adds to ``paper10``
PP_DISTANCE_FIELD = 7


def paper10_from_full11(obs11: torch.Tensor) -> torch.Tensor:
    """The paper's 10 fields from the original 11 (drops the privileged predator–prey distance, field 7)."""
    return torch.cat([obs11[..., :PP_DISTANCE_FIELD], obs11[..., PP_DISTANCE_FIELD + 1:]], -1)


class BotEvadeEnv(EnvBase):
    """Batched BotEvade arena: ``BotEvadeEnv(num_envs=N, **options)``, options as in :class:`BotEvadeConfig`.

    All N arenas advance in one tensor program; finished envs are reset individually (``_reset`` mask), each
    env draws from its own seeded stream (see :mod:`cellworld.rng`).

    Args:
        num_envs: N, the batch size.
        device: where the state and all tables live (CPU or CUDA).
        config: a :class:`BotEvadeConfig` (or pass its fields as keyword options).
        dtype: simulator float type; float64 (default) reproduces the original's Python floats.
        compile_engine: run the model step through ``torch.compile`` (see :class:`BotEvadeEngine`).

    On CPU the fused C kernel (option ``backend``, see :mod:`cellworld.kernel`) runs the whole env step, the action
    checks and the outputs in one call; ``self.engine.backend`` says which implementation runs.
    """

    def __init__(self, num_envs: int = 1, device="cpu", config: BotEvadeConfig | None = None,
                 dtype: torch.dtype = torch.float64, compile_engine: bool = False, **options):
        if config is not None and options:
            raise TypeError("pass either config= or keyword options, not both")
        self.config = config if config is not None else BotEvadeConfig.from_kwargs(**options)
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        super().__init__(device=device, batch_size=torch.Size([int(num_envs)]))
        self.engine = BotEvadeEngine(self.config, int(num_envs), self.device, dtype=dtype, compile=compile_engine)
        self.world = self.engine.world
        self._make_specs()
        self._obs_dim = 10 if self.config.observation == "paper10" else 11
        self._ended: torch.Tensor | None = None  # [N, 1] done flags of the last step (cleared by reset)

    @property
    def num_envs(self) -> int:
        return self.batch_size[0]

    def _make_specs(self) -> None:
        n, d = self.num_envs, self.device
        obs_dim = 10 if self.config.observation == "paper10" else 11
        flag = dict(n=2, shape=(n, 1), dtype=torch.bool, device=d)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(n, obs_dim), dtype=torch.float32, device=d),
            prey_pose=Unbounded(shape=(n, 3), dtype=torch.float32, device=d),
            predator_pose=Unbounded(shape=(n, 3), dtype=torch.float32, device=d),
            predator_visible=Categorical(**flag), puffed=Categorical(**flag), goal_reached=Categorical(**flag),
            success=Categorical(**flag),
            puff_count=Unbounded(shape=(n, 1), dtype=torch.int64, device=d),
            cost=Unbounded(shape=(n, 1), dtype=torch.float32, device=d),
            shape=(n,), device=d)
        if self.config.action == "discrete":
            self.action_spec = Categorical(n=self.world.num_free, shape=(n,), dtype=torch.int64, device=d)
        else:
            dim = 3 if self.config.wait_action else 2
            self.action_spec = Bounded(low=0.0, high=1.0, shape=(n, dim), dtype=torch.float32, device=d)
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=d)
        self.done_spec = Composite(done=Categorical(**flag), terminated=Categorical(**flag),
                                   truncated=Categorical(**flag), shape=(n,), device=d)

    # ------------------------------------------------------------------ TorchRL hooks
    def _set_seed(self, seed: int | None) -> None:
        self.engine.seed(0 if seed is None else int(seed))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs).to(self.device)
        if mask is None:
            mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        if self._ended is not None:
            self._ended = self._ended & ~mask.reshape(-1, 1)
        kernel = self.engine.kernel
        if kernel is not None:  # reset and outputs in one C call
            out = self._empty_outputs(with_reward=False)
            kernel.reset(self.engine.state, mask, out)
            return self._as_tensordict(out)
        self.engine.reset(mask)
        return self._observe(with_reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        ended = self._ended
        kernel = self.engine.kernel
        if kernel is not None:  # checks, destinations, all substeps and outputs in one C call
            action = self._checked_action(tensordict.get("action"))
            out = self._empty_outputs(with_reward=True)
            kernel.step(self.engine.state, action, self.config.action, out)
            td = self._as_tensordict(out)
        else:
            self.engine.step(self._destinations(tensordict.get("action")))
            td = self._observe(with_reward=True)
        if ended is not None and bool(ended.any()):
            # an env stepped after its episode ended (without a reset) stays done and earns nothing more
            td.set("reward", td.get("reward").masked_fill(ended, 0.0))
        # a plain attribute, not a buffer: set it without nn.Module.__setattr__'s look-ups (a per-step cost)
        self.__dict__["_ended"] = td.get("done")
        return td

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # _step returns the reward and all three done flags in their spec shapes and dtypes, so TorchRL's reshaping
        # of the reward and completion of missing done keys have nothing to do (about a quarter of its per-step
        # cost for one env); its type checks still run when asked for (run_type_checks)
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        return next_tensordict_out

    # ------------------------------------------------------------------ actions and observations
    def _checked_action(self, action: torch.Tensor) -> torch.Tensor:
        """Check an action batch's dtype and shape (not its values): int64 [N] cell indices or float [N, dim]."""
        cfg, n = self.config, self.num_envs
        if action is None:
            raise KeyError("the input TensorDict has no 'action' entry")
        action = action.to(self.device)
        if cfg.action == "discrete":
            if action.dtype.is_floating_point or action.dtype == torch.bool:
                raise TypeError(f"discrete BotEvade actions must be integer cell indices, got {action.dtype}")
            action = action.reshape(n) if action.numel() == n else action
            if action.shape != (n,):
                raise ValueError(f"expected discrete actions of shape ({n},), got {tuple(action.shape)}")
            return action if action.dtype == torch.int64 else action.to(torch.int64)
        dim = 3 if cfg.wait_action else 2
        if not action.dtype.is_floating_point:
            raise TypeError(f"continuous BotEvade actions must be floating point, got {action.dtype}")
        if action.shape != (n, dim):
            raise ValueError(f"expected continuous actions of shape ({n}, {dim}) = (x, y{', wait' if dim == 3 else ''})"
                             f", got {tuple(action.shape)}")
        # float16 / bfloat16 convert to float32 exactly
        return action if action.dtype in (torch.float32, torch.float64) else action.to(torch.float32)

    def _destinations(self, action: torch.Tensor) -> torch.Tensor:
        """Validate an action batch and turn it into the prey's requested destination cells [N] (torch engine)."""
        cfg = self.config
        action = self._checked_action(action)
        if cfg.action == "discrete":
            bad = (action < 0) | (action >= self.world.num_free)
            if bool(bad.any()):
                if cfg.invalid_action == "raise":
                    raise ValueError(f"discrete actions must be in [0, {self.world.num_free}), got "
                                     f"{action[bad][:5].tolist()}")
                action = action.clamp(0, self.world.num_free - 1)
            return self.world.free_ids[action]
        dim = 3 if cfg.wait_action else 2
        if bool(torch.isnan(action).any()):
            raise ValueError("NaN in BotEvade action")
        if bool(((action < 0) | (action > 1)).any()):
            if cfg.invalid_action == "raise":
                raise ValueError(f"continuous actions must lie in [0, 1], got min {action.min().item():.4g}, max "
                                 f"{action.max().item():.4g} (set invalid_action='clip' to clip them)")
            action = action.clamp(0, 1)
        eng = self.engine
        xy = action[:, :2].to(eng.dtype)
        if dim == 3:
            # "wait": the current position plus U(-j, j) jitter on each axis, clipped to the unit square
            stay = action[:, 2] > 0.5
            xy = torch.where(stay.unsqueeze(-1), eng.wait_target(stay), xy)
        return eng.snap(xy)

    def _empty_outputs(self, with_reward: bool) -> dict:
        """Fresh output tensors for the C kernel, in the key order of :meth:`_observe` (fresh every step: callers
        may keep the returned TensorDicts)."""
        n, d = self.num_envs, self.device
        f32, flag = dict(dtype=torch.float32, device=d), dict(dtype=torch.bool, device=d)
        out = {"observation": torch.empty(n, self._obs_dim, **f32), "prey_pose": torch.empty(n, 3, **f32),
               "predator_pose": torch.empty(n, 3, **f32), "predator_visible": torch.empty(n, 1, **flag),
               "puffed": torch.empty(n, 1, **flag), "goal_reached": torch.empty(n, 1, **flag),
               "puff_count": torch.empty(n, 1, dtype=torch.int64, device=d), "success": torch.empty(n, 1, **flag),
               "cost": torch.empty(n, 1, **f32), "terminated": torch.empty(n, 1, **flag),
               "truncated": torch.empty(n, 1, **flag), "done": torch.empty(n, 1, **flag)}
        if with_reward:
            out["reward"] = torch.empty(n, 1, **f32)
        return out

    def _as_tensordict(self, out: dict) -> TensorDictBase:
        # the tensors were made here with the right batch size and device: skip TensorDict's per-entry checks
        return TensorDict._new_unsafe(out, batch_size=self.batch_size, device=self.device)

    def _observe(self, with_reward: bool) -> TensorDictBase:
        s, cfg = self.engine.state, self.config
        f32 = torch.float32
        prey = torch.cat([s["prey_xy"], torch.deg2rad(s["prey_heading"]).unsqueeze(-1)], -1)
        pred = torch.cat([s["pred_xy"], torch.deg2rad(s["pred_heading"]).unsqueeze(-1)], -1)
        visible = s["visible"] if cfg.predator else torch.zeros_like(s["visible"])
        shown = torch.where(visible.unsqueeze(-1), pred, torch.zeros_like(pred))
        goal_dist = (s["prey_xy"] - self.engine.goal).norm(dim=-1, keepdim=True)
        pp = s["pp_dist"].unsqueeze(-1) if cfg.predator else torch.ones_like(goal_dist)
        puffed = s["puffed"].unsqueeze(-1)
        finished = s["finished"].unsqueeze(-1)
        fields = [prey, shown, goal_dist] + ([pp] if cfg.observation == "full11" else []) + [
            puffed.to(prey.dtype), s["cooldown"].unsqueeze(-1), finished.to(prey.dtype)]
        out = {
            "observation": torch.cat(fields, -1).to(f32),
            "prey_pose": prey.to(f32),
            "predator_pose": pred.to(f32),
            "predator_visible": visible.unsqueeze(-1),
            "puffed": puffed,
            "goal_reached": finished,
            "puff_count": s["puff_count"].unsqueeze(-1),
            "success": finished & (s["puff_count"] == 0).unsqueeze(-1),
            "cost": puffed.to(f32),
        }
        terminated = self.engine.stopped().unsqueeze(-1)
        if cfg.episode_mode == "fixed_length":
            terminated = s["captured"].unsqueeze(-1)
        truncated = (s["steps"] >= cfg.max_steps).unsqueeze(-1) & ~terminated
        out.update(terminated=terminated, truncated=truncated, done=terminated | truncated)
        if with_reward:
            out["reward"] = (cfg.reward_puff * puffed.to(f32) + cfg.reward_goal * finished.to(f32))
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ rendering
    def render(self, index: int = 0, show_visibility: bool = False, width: int = 800, trail=None):
        """An RGB frame (H × W × 3 uint8) of env ``index`` (see :func:`cellworld.render.render_frame`)."""
        from .render import render_frame
        s = self.engine.state
        pred = self.config.predator
        return render_frame(self.world, s["prey_xy"][index], s["prey_heading"][index],
                            s["pred_xy"][index] if pred else None, s["pred_heading"][index] if pred else None,
                            predator_visible=bool(s["visible"][index]), cooldown=float(s["cooldown"][index]),
                            puff_radius=self.config.capture_radius, show_visibility=show_visibility, width=width,
                            trail=trail, goal_radius=self.config.goal_radius)

    # The simulator state (positions, plans, waits, cool-downs, clocks, random streams) travels in the module's
    # state_dict under "sim.<key>" (and the Python RNG's in the extra state), so torch.save(env.state_dict())
    # checkpoints an env mid-episode.
    def _save_to_state_dict(self, destination, prefix, keep_vars):
        super()._save_to_state_dict(destination, prefix, keep_vars)
        for k, v in self.engine.state.items():
            destination[f"{prefix}sim.{k}"] = v.clone()

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        head = f"{prefix}sim."
        sim = {k[len(head):]: state_dict.pop(k) for k in list(state_dict) if k.startswith(head)}
        expected = set(self.engine.state)
        if sim and set(sim) != expected:
            error_msgs.append(f"BotEvadeEnv simulator state keys differ: missing {sorted(expected - set(sim))}, "
                              f"unexpected {sorted(set(sim) - expected)}")
        elif sim:
            self.engine.load_state_dict({"state": sim})
        elif strict:
            missing_keys.extend(f"{head}{k}" for k in sorted(expected))
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                                      error_msgs)

    def get_extra_state(self):
        return {"python_rng": self.engine.python_rng.state_dict()} if self.engine.python_rng is not None else {}

    def set_extra_state(self, state) -> None:
        if state.get("python_rng") is not None and self.engine.python_rng is not None:
            self.engine.python_rng.load_state_dict(state["python_rng"])
