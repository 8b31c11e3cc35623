"""Per-environment random streams without a Python loop over environments.

The default is a counter-based generator (SplitMix64 over (key, counter), :func:`counter_uniform`): every
environment owns a 64-bit key derived from (seed, env index) and a counter, so a draw is one vectorised hash and an
environment's stream depends only on its own seed and history, never on the batch size or other environments.
Key and counter live in the simulator state, so the step stays a pure tensor function (it compiles).

``PythonRNG`` reproduces the original cellworld code, which draws from Python's ``random`` module
(``random.choice``); with one ``random.Random(seed)`` per environment it replays recorded traces of the original
exactly. It loops over environments in Python and is meant for fidelity tests, not training.
"""
from __future__ import annotations

import random

import torch

_GOLDEN = -7046029254386353131  # 0x9E3779B97F4A7C15 as int64
_M1 = -4658895280553007687      # 0xBF58476D1CE4E5B9
_M2 = -7723592293110705685      # 0x94D049BB133111EB


def _lsr(x: torch.Tensor, k: int) -> torch.Tensor:
    """Logical right shift of int64 tensors."""
    return (x >> k) & ((1 << (64 - k)) - 1)


def _mix(z: torch.Tensor) -> torch.Tensor:
    z = (z ^ _lsr(z, 30)) * _M1
    z = (z ^ _lsr(z, 27)) * _M2
    return z ^ _lsr(z, 31)


def counter_keys(seed: int, index: torch.Tensor) -> torch.Tensor:
    """Stream keys of environments ``index`` for ``seed``."""
    base = _mix(torch.full_like(index, int(seed) & ((1 << 63) - 1)) * _GOLDEN + 0x1234567)
    return _mix(base + index * _GOLDEN)


def counter_uniform(key: torch.Tensor, counter: torch.Tensor, mask: torch.Tensor | None = None,
                    dtype=torch.float64):
    """One U[0, 1) draw per environment from (key, counter) [N]; returns (draws, new counter). Only environments
    in ``mask`` advance their counter. Pure function, so it compiles."""
    counter = counter + (1 if mask is None else mask.long())
    bits = _lsr(_mix(key + counter * _GOLDEN), 11)
    return bits.to(dtype) * (2.0 ** -53), counter


class PythonRNG:
    """The original's draws: ``random.Random(seed).choice`` per environment (``_randbelow(n)``)."""

    def __init__(self, num_envs: int, device: torch.device):
        self.device = device
        self.streams = [random.Random(0) for _ in range(num_envs)]

    def seed(self, seed: int, index: torch.Tensor | None = None) -> None:
        idx = range(len(self.streams)) if index is None else index.tolist()
        for i in idx:
            self.streams[i] = random.Random(int(seed) + i)

    def uniform(self, mask=None, dtype=torch.float64) -> torch.Tensor:
        on = [True] * len(self.streams) if mask is None else mask.tolist()
        return torch.tensor([s.random() if m else 0.0 for s, m in zip(self.streams, on)], dtype=dtype,
                            device=self.device)

    def randint(self, high, mask=None) -> torch.Tensor:
        n = len(self.streams)
        highs = torch.as_tensor(high).expand(n).tolist()
        on = [True] * n if mask is None else mask.tolist()
        return torch.tensor([s._randbelow(int(h)) if m and h > 0 else 0
                             for s, h, m in zip(self.streams, highs, on)], dtype=torch.long, device=self.device)

    def state_dict(self) -> dict:
        return {"streams": [s.getstate() for s in self.streams]}

    def load_state_dict(self, state: dict) -> None:
        for s, st in zip(self.streams, state["streams"]):
            s.setstate(st)
