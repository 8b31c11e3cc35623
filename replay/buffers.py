"""The replay buffers of the training loop — uniform windows, PER and TISB — and their config schemas.

Each builder returns a :class:`WindowReplayBuffer` over ``LazyTensorStorage(capacity, device)`` that samples B
windows of H rows (``sample()`` returns [B·H]). The ``buffer`` config group (``conf/buffer/*.yaml``) names a builder
in ``_target_`` and its keyword options in ``options``; ``kind`` says what the buffer asks of the agent and is
checked at start-up (``uniform``: nothing; ``per``: a |δ| priority per window; ``tisb``: rewards that may be
amplified). The schemas below type every option, so a misspelt or mistyped one fails when Hydra composes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from .per import PrioritizedWindowSampler
from .slice_sampler import WindowSampler
from .tisb import NegativeRewardAmplifier, TISBSampler

__all__ = ["WindowReplayBuffer", "per_buffer", "tisb_buffer", "uniform_buffer", "window_buffer"]


class WindowReplayBuffer(TensorDictReplayBuffer):
    """torchrl's ``TensorDictReplayBuffer`` whose :meth:`update_tensordict_priority` also serves
    :class:`PrioritizedWindowSampler` (torchrl's own method only knows its ``PrioritizedSampler``)."""

    def update_tensordict_priority(self, data: TensorDictBase) -> None:
        """Priorities from ``data[priority_key]`` (one per window) at ``data["index"]`` (window starts or the flat
        sample index); a no-op for buffers whose sampler keeps no priorities."""
        if isinstance(self.sampler, PrioritizedWindowSampler):
            return self.update_priority(data.get("index"), data.get(self.priority_key))
        return super().update_tensordict_priority(data)


def window_buffer(sampler, capacity: int, batch_size: int, slice_len: int, device="cpu", seed: int | None = None,
                  transform=None) -> WindowReplayBuffer:
    """The buffer around ``sampler`` (B = ``batch_size`` windows of H = ``slice_len`` rows per sample).

    Args:
        sampler: a window sampler (its ``slice_len`` is H).
        capacity: storage size in rows (transitions).
        batch_size: B; the buffer's row batch size is B·H.
        slice_len: H.
        device: storage device.
        seed: seeds the buffer's generator (sampling is reproducible; the generator is part of ``state_dict``).
        transform: an optional sample-time transform (TISB's amplifier).

    Raises:
        ValueError: sizes < 1, or H > capacity.
    """
    if int(capacity) < 1 or int(batch_size) < 1 or int(slice_len) < 1:
        raise ValueError(f"capacity, batch_size and slice_len must be >= 1, got {capacity}, {batch_size}, "
                         f"{slice_len}")
    if int(slice_len) > int(capacity):
        raise ValueError(f"slice_len {slice_len} exceeds the capacity {capacity}")
    generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
    rb = WindowReplayBuffer(storage=LazyTensorStorage(int(capacity), device=device), sampler=sampler,
                            batch_size=int(batch_size) * int(slice_len), generator=generator)
    if transform is not None:
        rb.append_transform(transform)
    return rb


def uniform_buffer(capacity: int, batch_size: int, slice_len: int = 3, device="cpu", seed: int | None = None, *,
                   weighting: str = "episode") -> WindowReplayBuffer:
    """Uniform windows (:class:`WindowSampler`): ``weighting`` "episode" (an episode, then a crop) | "window"."""
    return window_buffer(WindowSampler(int(slice_len), weighting=weighting), capacity, batch_size, slice_len,
                         device, seed)


def per_buffer(capacity: int, batch_size: int, slice_len: int = 1, device="cpu", seed: int | None = None, *,
               alpha: float = 0.6, beta: float = 0.4, beta_end: float = 1.0, beta_steps: int = 100_000,
               eps: float = 1e-6, anneal_on_sample: bool = True) -> WindowReplayBuffer:
    """Proportional PER over window starts (:class:`PrioritizedWindowSampler`, whose docstring has the options);
    ``slice_len=1`` for transitions."""
    sampler = PrioritizedWindowSampler(int(slice_len), alpha=alpha, beta=beta, beta_end=beta_end,
                                       beta_steps=beta_steps, eps=eps, anneal_on_sample=anneal_on_sample)
    return window_buffer(sampler, capacity, batch_size, slice_len, device, seed)


def tisb_buffer(capacity: int, batch_size: int, slice_len: int = 3, device="cpu", seed: int | None = None, *,
                fraction: float = 0.5, mode: str = "pool", pool_factor: int = 5, fill: str = "uniform",
                weighting: str = "window", rebalance: bool = True, amplify: bool = True,
                amplification: float = 200.0, amplified_key=None) -> WindowReplayBuffer:
    """TISB: :class:`TISBSampler` (``fraction`` of windows with a puff; ``rebalance=False``: plain uniform windows)
    plus :class:`NegativeRewardAmplifier` (rewards < 0 × ``amplification`` when sampled, written to
    ``amplified_key`` or over ``("next", "reward")``; ``amplify=False``: none).

    Raises:
        TypeError: ``rebalance=False`` with options only the rebalancing sampler takes.
    """
    if rebalance:
        sampler = TISBSampler(fraction, mode, pool_factor=pool_factor, fill=fill, slice_len=int(slice_len),
                              weighting=weighting)
    else:
        defaults = {"fraction": 0.5, "mode": "pool", "pool_factor": 5, "fill": "uniform"}
        bad = sorted(k for k, v in (("fraction", fraction), ("mode", mode), ("pool_factor", pool_factor),
                                    ("fill", fill)) if v != defaults[k])
        if bad:
            raise TypeError(f"TISB options {bad} need rebalance=True")
        sampler = WindowSampler(int(slice_len), weighting=weighting)
    if isinstance(amplified_key, list):  # YAML lists → TensorDict nested keys
        amplified_key = tuple(amplified_key)
    transform = NegativeRewardAmplifier(amplification, out_key=amplified_key) if amplify else None
    return window_buffer(sampler, capacity, batch_size, slice_len, device, seed, transform)


# ---------------------------------------------------------------------------------------------- config schemas
@dataclass
class UniformOptions:
    weighting: str = "window"                # every valid window equally likely | "episode": episode, then a crop


@dataclass
class PEROptions:
    alpha: float = 0.6
    beta: float = 0.4
    beta_end: float = 1.0
    beta_steps: Optional[int] = None          # None: the run's number of updates (set at start-up)
    eps: float = 1e-6


@dataclass
class TISBOptions:
    fraction: float = 0.5
    mode: str = "pool"
    pool_factor: int = 5
    rebalance: bool = True
    amplify: bool = True
    amplification: float = 200.0
    amplified_key: Optional[List[str]] = None
    weighting: str = "window"


@dataclass
class UniformBufferConfig:
    _target_: str = "replay.buffers.uniform_buffer"
    kind: str = "uniform"
    options: UniformOptions = field(default_factory=UniformOptions)


@dataclass
class PERBufferConfig:
    _target_: str = "replay.buffers.per_buffer"
    kind: str = "per"
    options: PEROptions = field(default_factory=PEROptions)


@dataclass
class TISBBufferConfig:
    _target_: str = "replay.buffers.tisb_buffer"
    kind: str = "tisb"
    amplify_targets: str = "both"             # which TD-MPC2 losses see amplified rewards: both | reward | td_target
    options: TISBOptions = field(default_factory=TISBOptions)
