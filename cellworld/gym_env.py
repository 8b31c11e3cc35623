"""``gymnasium.make("cellworld/BotEvade-v0", world="21_05", **options)``: a single-env gymnasium view of the same
batched TorchRL environment (:class:`cellworld.env.BotEvadeEnv` with ``num_envs=1``); no second implementation.

On CPU with the C kernel (the default) ``step`` and ``reset`` call the kernel directly on preallocated output
buffers instead of going through TorchRL's ``EnvBase.step``: the same simulator call and the same outputs
(``tests/test_gym_fast.py`` checks bit-identical trajectories), without the TensorDict and spec machinery: about
11× the TorchRL path's env steps/s (docs/BENCHMARKS.md §Arena speed). ``fast=False`` or an engine without the
kernel (another device, ``backend="torch"``, options only the torch engine has) takes the TorchRL path.
"""
from __future__ import annotations

import ctypes
import math
import operator

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict

from .env import BotEvadeEnv
from .kernel.backend import _ACTION_DISCRETE, _ACTION_F32, OUTPUT_ORDER, STATE_ORDER, _Outputs

_INT64 = (-2 ** 63, 2 ** 63)


class BotEvadeGymEnv(gymnasium.Env):
    """One BotEvade arena behind the gymnasium API. Options are those of :class:`cellworld.config.BotEvadeConfig`.

    ``info`` carries ``puff_count``, ``cost`` (= puffed this step), ``predator_visible`` and, at the end of an
    episode, ``is_success`` (goal reached without a puff) like the original. ``fast`` (default True): step the C
    kernel directly (see the module docstring); the simulator state lives in ``self.env`` either way.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, device: str = "cpu", fast: bool = True, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(fast, bool):
            raise TypeError(f"fast must be True or False, got {fast!r}")
        self.render_mode = render_mode
        self.env = BotEvadeEnv(num_envs=1, device=device, **options)
        cfg = self.env.config
        dim = 10 if cfg.observation == "paper10" else 11
        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float32)
        self._discrete = cfg.action == "discrete"
        if self._discrete:
            self.action_space = spaces.Discrete(self.env.world.num_free)
        else:
            self.action_space = spaces.Box(0.0, 1.0, (3 if cfg.wait_action else 2,), dtype=np.float32)
        self._seeded = False
        self._kernel = _KernelCall(self.env) if fast and self.env.engine.kernel is not None else None

    @property
    def fast(self) -> bool:
        """Whether ``step`` / ``reset`` call the C kernel directly (False: through TorchRL's ``EnvBase``)."""
        return self._kernel is not None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            # without a seed the first reset draws one from gymnasium's np_random, so runs differ unless seeded
            self.env.set_seed(int(seed) if seed is not None else int(self.np_random.integers(2 ** 31)))
            self._seeded = True
        k = self._kernel
        if k is not None:
            return k.reset()
        td = self.env.reset()
        return self._obs(td), self._info(td, end=False)

    def step(self, action):
        k = self._kernel
        if self._discrete:
            a = self._discrete_index(action)
            if k is not None:
                return k.step_discrete(a)
            a = torch.tensor([a], dtype=torch.long)
        else:
            arr = np.asarray(action, dtype=np.float32)
            if k is not None:
                return k.step_continuous(arr)
            a = torch.as_tensor(arr).reshape(1, -1)
        td = self.env.step(TensorDict(action=a.to(self.env.device), batch_size=[1]))["next"]
        terminated = bool(td["terminated"])
        truncated = bool(td["truncated"])
        return (self._obs(td), float(td["reward"]), terminated, truncated,
                self._info(td, end=terminated or truncated))

    def _discrete_index(self, action) -> int:
        """One integer free-cell index from ``action``; out of range stays out of range (the env raises or clips
        it, per ``invalid_action``), limited to [-1, n] so that it cannot overflow."""
        n = self.action_space.n
        if (type(action) is int and _INT64[0] <= action < _INT64[1]) or type(action) is np.int64:
            return min(max(int(action), -1), n)  # the common case, without numpy conversions
        raw = np.asarray(action)
        ok = raw.size == 1 and raw.dtype != bool and np.issubdtype(raw.dtype, np.number)
        value = float(raw.reshape(-1)[0]) if ok else math.nan
        if not value.is_integer():
            raise ValueError(f"a discrete BotEvade action is one integer free-cell index in [0, {n}), got {action!r}")
        return int(min(max(value, -1), n))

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


class _KernelCall:
    """The C kernel of one ``BotEvadeEnv(num_envs=1)`` bound once: the output tensors (allocated once and reused,
    read through numpy views), the action buffer and the ctypes arguments. It reproduces ``BotEvadeEnv._step`` /
    ``_reset`` and the gym wrapper's outputs for one env, TorchRL's checks included (a step after the episode
    ended without a reset stays done and earns 0; done after a reset is an error)."""

    def __init__(self, env: BotEvadeEnv):
        self.env, self.kernel = env, env.engine.kernel
        self.out = env._empty_outputs(with_reward=True)
        v = {k: t.numpy() for k, t in self.out.items()}  # views of the output tensors
        self.obs, self.reward, self.flags = v["observation"][0], v["reward"][0], v
        self.step_out = ctypes.byref(_Outputs(**{k: self.out[k].data_ptr() for k in OUTPUT_ORDER}))
        # a reset writes no reward, as BotEvadeEnv._reset
        self.reset_out = ctypes.byref(_Outputs(**{k: self.out[k].data_ptr() for k in OUTPUT_ORDER if k != "reward"}))
        self.params, self.tables = ctypes.byref(self.kernel._params), ctypes.byref(self.kernel._tables_struct)
        cfg = env.config
        self.dim = 3 if cfg.wait_action else 2
        self.cont = torch.empty(1, self.dim, dtype=torch.float32)
        self.cont_np = self.cont.numpy()[0]
        self.disc = torch.empty(1, dtype=torch.int64)
        self.disc_np = self.disc.numpy()
        self.mask = torch.ones(1, dtype=torch.bool)
        self.state_tensors = operator.itemgetter(*STATE_ORDER)
        self.bound: tuple | None = None  # the state tensors self.state_ptr points at
        self.state_ptr = None
        self.ended = False  # done after the last step (BotEvadeEnv._ended for this path)

    def _state(self, state: dict):
        """The kernel's C ``State`` of ``state``, re-bound (and checked) only when a state tensor was replaced,
        e.g. by ``load_state_dict``."""
        bound = self.bound
        if bound is None or not all(map(operator.is_, self.state_tensors(state), bound)):
            self.state_ptr = self.kernel._state_pointer(state)
            self.bound = self.state_tensors(state)  # after _state_pointer, which may make tensors contiguous
        return self.state_ptr

    def reset(self):
        self.kernel.lib.be_reset(self.params, self.tables, self._state(self.env.engine.state), self.mask.data_ptr(),
                                 self.reset_out, torch.get_num_threads())
        f = self.flags
        if f["done"][0, 0] or f["terminated"][0, 0] or f["truncated"][0, 0]:
            raise RuntimeError(f"The done entry was True after a call to reset() in env {self.env}.")
        self.ended = False
        return self.obs.copy(), self._info(end=False)

    def step_continuous(self, arr: np.ndarray):
        if arr.size != self.dim:  # the TorchRL path's shape error
            self.env._checked_action(torch.as_tensor(arr).reshape(1, -1))
        self.cont_np[:] = arr.reshape(-1)
        return self._step(self.cont, _ACTION_F32, "continuous")

    def step_discrete(self, index: int):
        self.disc_np[0] = index
        return self._step(self.disc, _ACTION_DISCRETE, "discrete")

    def _step(self, action: torch.Tensor, code: int, kind: str):
        state = self.env.engine.state
        err = self.kernel.lib.be_step(self.params, self.tables, self._state(state), action.data_ptr(), code,
                                      self.step_out, torch.get_num_threads())
        if err:  # the state is untouched: the kernel's own call raises its error message
            self.kernel.step(state, action, kind)
            raise RuntimeError(f"the C kernel returned error code {err}")
        f = self.flags
        terminated, truncated = bool(f["terminated"][0, 0]), bool(f["truncated"][0, 0])
        reward = 0.0 if self.ended else float(self.reward[0])
        self.ended = bool(f["done"][0, 0])
        return self.obs.copy(), reward, terminated, truncated, self._info(end=terminated or truncated)

    def _info(self, end: bool) -> dict:
        f = self.flags
        info = {"puff_count": int(f["puff_count"][0, 0]), "cost": float(f["cost"][0, 0]),
                "predator_visible": bool(f["predator_visible"][0, 0])}
        if end:
            info["is_success"] = bool(f["success"][0, 0])
        return info
