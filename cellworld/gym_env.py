"""``gymnasium.make("cellworld/BotEvade-v0", world="21_05", **options)``: a single-env gymnasium view of the same
batched TorchRL environment (:class:`cellworld.env.BotEvadeEnv` with ``num_envs=1``); no second implementation."""
from __future__ import annotations

import math

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict

from .env import BotEvadeEnv


class BotEvadeGymEnv(gymnasium.Env):
    """One BotEvade arena behind the gymnasium API. Options are those of :class:`cellworld.config.BotEvadeConfig`.

    ``info`` carries ``puff_count``, ``cost`` (= puffed this step), ``predator_visible`` and, at the end of an
    episode, ``is_success`` (goal reached without a puff) like the original.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, device: str = "cpu", **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.env = BotEvadeEnv(num_envs=1, device=device, **options)
        cfg = self.env.config
        dim = 10 if cfg.observation == "paper10" else 11
        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float32)
        if cfg.action == "discrete":
            self.action_space = spaces.Discrete(self.env.world.num_free)
        else:
            self.action_space = spaces.Box(0.0, 1.0, (3 if cfg.wait_action else 2,), dtype=np.float32)
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            # without a seed the first reset draws one from gymnasium's np_random, so runs differ unless seeded
            self.env.set_seed(int(seed) if seed is not None else int(self.np_random.integers(2 ** 31)))
            self._seeded = True
        td = self.env.reset()
        return self._obs(td), self._info(td, end=False)

    def step(self, action):
        if self.env.config.action == "discrete":
            raw = np.asarray(action)
            ok = raw.size == 1 and raw.dtype != bool and np.issubdtype(raw.dtype, np.number)
            value = float(raw.reshape(-1)[0]) if ok else math.nan
            if not value.is_integer():
                raise ValueError(f"a discrete BotEvade action is one integer free-cell index in [0, "
                                 f"{self.action_space.n}), got {action!r}")
            # out of range stays out of range (the env raises or clips it, per invalid_action), without overflow
            a = torch.tensor([int(min(max(value, -1), self.action_space.n))], dtype=torch.long)
        else:
            a = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(1, -1)
        td = self.env.step(TensorDict(action=a.to(self.env.device), batch_size=[1]))["next"]
        terminated = bool(td["terminated"])
        truncated = bool(td["truncated"])
        return (self._obs(td), float(td["reward"]), terminated, truncated,
                self._info(td, end=terminated or truncated))

    def render(self):
        return self.env.render(0) if self.render_mode == "rgb_array" else None

    @staticmethod
    def _obs(td) -> np.ndarray:
        return td["observation"][0].cpu().numpy()

    @staticmethod
    def _info(td, end: bool) -> dict:
        info = {"puff_count": int(td["puff_count"]), "cost": float(td["cost"]),
                "predator_visible": bool(td["predator_visible"])}
        if end:
            info["is_success"] = bool(td["success"])
        return info
