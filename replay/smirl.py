"""SMiRL (Berseth et al., ICLR 2021) as a stateful TorchRL env transform (docs/PAPER.md §SMiRL).

Per env, a per-episode density over selected observation dims: an independent Gaussian per dim whose mean and
std are those of the states seen so far in the current episode (std floored at ``std_floor``, arena units). It is
reset at each env's episode start to hold only the reset state. At every step the intrinsic reward is
``r_s = clip(log p(s_{t+1}), −300, 300)`` under the density fitted **before** adding s_{t+1}; then s_{t+1} is
added. r_s is written to ``("next","smirl_reward")`` and the bonus coef·r_s to ``("next","smirl_bonus")``; the reward
becomes ``reward + coef·r_s`` (``"bonus"``), ``coef·r_s`` (``"replace"``) or stays the task reward (``"none"``).

The training loop uses ``mode="none"``: the replay buffer then stores the task reward (what TISB labels and
amplifies: puffs only, never a negative bonus) and :class:`AddIntrinsicReward`, a replay transform, adds the stored
bonus to the sampled rewards the losses read. The observation is augmented with the density's sufficient statistics and the
time index, ``[obs, mean (d), std (d), t/max_steps]``, so the reward is Markov in what the agent sees.

Running sums (count [*B,1], Σx and Σx² [*B,d]) are float64 tensors updated for all envs at once; partial resets
(``"_reset"`` [*B,1]) reset only the selected envs.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["AddIntrinsicReward", "SMiRLTransform"]

_LOG_2PI = math.log(2.0 * math.pi)


class SMiRLTransform(Transform):
    """Surprise-minimising intrinsic reward and density-augmented observation for a batched env.

    Args:
        dims: observation dims modelled by the density, default (0, 1) = prey x, y of ``BotEvadeEnv``.
        coef: λ, scale of the intrinsic reward, default 0.01.
        mode: ``"bonus"`` (reward + λ·r_s, default), ``"replace"`` (λ·r_s) or ``"none"`` (task reward unchanged;
            the bonus is only written to ``bonus_key``).
        std_floor: minimum std of each dim, default 0.01 (arena units).
        clip: r_s is clipped to [−clip, clip], default 300.
        max_steps: normaliser of the time feature t/max_steps; ``None`` reads the parent env's
            ``config.max_steps`` (300 for BotEvadeEnv) and falls back to 300.
        augment: append [mean, std, t/max_steps] to the observation (default True).
        observation_key, reward_key: default ``"observation"`` and ``"reward"``.
        smirl_key: key of the logged intrinsic reward r_s (before λ), default ``"smirl_reward"``.
        bonus_key: key of the bonus λ·r_s, default ``"smirl_bonus"``.
    """

    def __init__(self, dims: Sequence[int] = (0, 1), coef: float = 0.01, mode: str = "bonus",
                 std_floor: float = 0.01, clip: float = 300.0, max_steps: int | None = None, augment: bool = True,
                 observation_key="observation", reward_key="reward", smirl_key="smirl_reward",
                 bonus_key="smirl_bonus"):
        if mode not in ("bonus", "replace", "none"):
            raise ValueError(f"SMiRL mode must be 'bonus', 'replace' or 'none', got {mode!r}")
        dims = [int(d) for d in dims]
        if not dims or len(set(dims)) != len(dims) or min(dims) < 0:
            raise ValueError(f"SMiRL dims must be distinct non-negative indices, got {dims}")
        if not std_floor > 0:
            raise ValueError(f"SMiRL std_floor must be > 0, got {std_floor}")
        if max_steps is not None and int(max_steps) < 1:
            raise ValueError(f"SMiRL max_steps must be >= 1, got {max_steps}")
        super().__init__(in_keys=[observation_key], out_keys=[observation_key])
        self.register_buffer("dims", torch.tensor(dims, dtype=torch.long))
        self.coef, self.mode, self.std_floor, self.clip = float(coef), mode, float(std_floor), float(clip)
        self._max_steps = None if max_steps is None else int(max_steps)
        self.augment = bool(augment)
        self.observation_key, self.reward_key, self.smirl_key = observation_key, reward_key, smirl_key
        self.bonus_key = bonus_key
        self.count: torch.Tensor | None = None     # [*B, 1] states in the density
        self.sum: torch.Tensor | None = None       # [*B, d] Σ x
        self.sumsq: torch.Tensor | None = None     # [*B, d] Σ x²
        self.t: torch.Tensor | None = None         # [*B, 1] steps since the episode start

    @property
    def d(self) -> int:
        return int(self.dims.numel())

    @property
    def max_steps(self) -> int:
        if self._max_steps is not None:
            return self._max_steps
        parent = self.parent
        cfg = getattr(getattr(parent, "base_env", None), "config", None) if parent is not None else None
        return int(getattr(cfg, "max_steps", 300))

    # ------------------------------------------------------------------ density
    def density(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean [*B,d], std [*B,d]) of the current per-env densities (population std, floored)."""
        mean = self.sum / self.count
        var = (self.sumsq / self.count - mean.pow(2)).clamp_min(0.0)
        return mean, var.sqrt().clamp_min(self.std_floor)

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """log p(x) [*B,1] under the current densities, x [*B,d] (float64)."""
        mean, std = self.density()
        z = (x - mean) / std
        return (-0.5 * z.pow(2) - std.log() - 0.5 * _LOG_2PI).sum(-1, keepdim=True)

    def _select(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.index_select(-1, self.dims.to(obs.device)).to(torch.float64)

    def _augmented(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.augment:
            return obs
        mean, std = self.density()
        tfeat = self.t / self.max_steps
        return torch.cat([obs, mean.to(obs.dtype), std.to(obs.dtype), tfeat.to(obs.dtype)], -1)

    # ------------------------------------------------------------------ env hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obs = tensordict_reset.get(self.observation_key)
        x = self._select(obs)
        batch = obs.shape[:-1]
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        if self.count is None or self.count.shape[:-1] != batch or reset is None:
            mask = torch.ones(*batch, 1, dtype=torch.bool, device=obs.device)
        else:
            mask = reset.reshape(*batch, -1).any(-1, keepdim=True).to(obs.device)
        if self.count is None or self.count.shape[:-1] != batch:
            z = torch.zeros(*batch, 1, dtype=torch.float64, device=obs.device)
            self.count, self.t = z.clone(), z.clone()
            self.sum = torch.zeros_like(x)
            self.sumsq = torch.zeros_like(x)
        self.count = torch.where(mask, torch.ones_like(self.count), self.count)
        self.t = torch.where(mask, torch.zeros_like(self.t), self.t)
        self.sum = torch.where(mask, x, self.sum)
        self.sumsq = torch.where(mask, x * x, self.sumsq)
        tensordict_reset.set(self.observation_key, self._augmented(obs))
        tensordict_reset.set(self.smirl_key, torch.zeros(*batch, 1, dtype=torch.float32, device=obs.device))
        tensordict_reset.set(self.bonus_key, torch.zeros(*batch, 1, dtype=torch.float32, device=obs.device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.count is None:
            raise RuntimeError("SMiRLTransform: reset the env before stepping it")
        obs = next_tensordict.get(self.observation_key)
        x = self._select(obs)
        r_s = self.log_prob(x).clamp(-self.clip, self.clip)              # density fitted before adding s_{t+1}
        self.count = self.count + 1
        self.sum = self.sum + x
        self.sumsq = self.sumsq + x * x
        self.t = self.t + 1
        reward = next_tensordict.get(self.reward_key)
        bonus = (self.coef * r_s).to(reward.dtype).reshape(reward.shape)
        if self.mode != "none":
            next_tensordict.set(self.reward_key, reward + bonus if self.mode == "bonus" else bonus)
        next_tensordict.set(self.smirl_key, r_s.to(torch.float32))
        next_tensordict.set(self.bonus_key, bonus.to(torch.float32))
        next_tensordict.set(self.observation_key, self._augmented(obs))
        return next_tensordict

    # the per-env densities travel in the module's state_dict (checkpoint / resume mid-episode)
    _STATE = ("count", "sum", "sumsq", "t")

    def get_extra_state(self):
        return {k: getattr(self, k) for k in self._STATE}

    def set_extra_state(self, state) -> None:
        for k in self._STATE:
            setattr(self, k, None if state.get(k) is None else state[k].clone())

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("SMiRLTransform is stateful and works inside a TransformedEnv only")

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = observation_spec[self.observation_key]
        shape = spec.shape
        if int(self.dims.max()) >= shape[-1]:
            raise ValueError(f"SMiRL dims {self.dims.tolist()} out of range for a {shape[-1]}-dim observation")
        if self.augment:
            new = Unbounded(shape=(*shape[:-1], shape[-1] + 2 * self.d + 1), dtype=spec.dtype, device=spec.device)
            observation_spec[self.observation_key] = new
        for key in (self.smirl_key, self.bonus_key):
            observation_spec[key] = Unbounded(shape=(*shape[:-1], 1), dtype=torch.float32, device=spec.device)
        return observation_spec

    def extra_repr(self) -> str:
        return (f"dims={self.dims.tolist()}, coef={self.coef}, mode={self.mode!r}, std_floor={self.std_floor}, "
                f"clip={self.clip}, augment={self.augment}")


class AddIntrinsicReward(Transform):
    """Replay-buffer transform: adds the stored intrinsic bonus to the **sampled** rewards the losses read.

    Stored rows keep the task reward (so samplers such as TISB see puffs only); append this after any reward
    transform (e.g. TISB's amplifier) so a puff is amplified and the bonus is not. ``mode="bonus"``:
    r ← r + bonus; ``"replace"``: r ← bonus.

    Args:
        bonus_key: stored bonus, default ``("next", "smirl_bonus")``.
        reward_keys: the sampled reward entries to change, default ``[("next", "reward")]`` (add TISB's
            ``amplified_key`` when it writes one).
        mode: ``"bonus"`` or ``"replace"``.
    """

    def __init__(self, bonus_key=("next", "smirl_bonus"), reward_keys=(("next", "reward"),), mode: str = "bonus"):
        if mode not in ("bonus", "replace"):
            raise ValueError(f"AddIntrinsicReward mode must be 'bonus' or 'replace', got {mode!r}")
        reward_keys = list(reward_keys)
        super().__init__(in_keys=[bonus_key, *reward_keys], out_keys=reward_keys)
        self.bonus_key, self.reward_keys, self.mode = bonus_key, reward_keys, mode

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        bonus = tensordict.get(self.bonus_key)
        for key in self.reward_keys:
            reward = tensordict.get(key)
            bonus_r = bonus.to(reward.dtype).reshape(reward.shape)
            tensordict.set(key, reward + bonus_r if self.mode == "bonus" else bonus_r)
        return tensordict

    _call = forward

    def _inv_call(self, tensordict):
        return tensordict                                   # writes are stored unchanged

    def extra_repr(self) -> str:
        return f"bonus_key={self.bonus_key}, reward_keys={self.reward_keys}, mode={self.mode!r}"
