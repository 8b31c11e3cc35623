"""``make_replay_buffer``: one factory for the uniform, PER and TISB replay buffers of the training loop."""
from __future__ import annotations

from typing import Any

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from .per import PrioritizedWindowSampler
from .slice_sampler import WindowSampler
from .tisb import NegativeRewardAmplifier, TISBSampler

__all__ = ["BUFFER_KINDS", "make_replay_buffer"]

BUFFER_KINDS = ("uniform", "per", "tisb")

_OPTIONS = {
    "uniform": {"weighting"},
    "per": {"alpha", "beta", "beta_end", "beta_steps", "eps", "anneal_on_sample"},
    "tisb": {"weighting", "fraction", "mode", "pool_factor", "fill", "rebalance", "amplify", "amplification",
             "amplified_key"},
}


def make_replay_buffer(kind: str, capacity: int, batch_size: int, slice_len: int = 3, device="cpu",
                       seed: int | None = None, **options: Any) -> TensorDictReplayBuffer:
    """A ready ``TensorDictReplayBuffer`` over ``LazyTensorStorage(capacity, device)`` sampling B windows of H rows.

    Args:
        kind: ``"uniform"`` (:class:`WindowSampler`), ``"per"`` (:class:`PrioritizedWindowSampler`; ``slice_len=1``
            for transitions) or ``"tisb"`` (:class:`TISBSampler` + :class:`NegativeRewardAmplifier`).
        capacity: storage size in rows (transitions).
        batch_size: B, windows per sample; the buffer's row batch size is B·H and ``sample()`` returns [B·H].
        slice_len: H, transitions per window (default 3).
        device: storage device.
        seed: seeds the buffer's generator (sampling is reproducible; the generator is part of ``state_dict``).
        **options: per kind —
            uniform: ``weighting`` ("episode" | "window").
            per: ``alpha`` 0.6, ``beta`` 0.4, ``beta_end`` 1.0, ``beta_steps`` 100_000, ``eps`` 1e-6,
            ``anneal_on_sample`` True.
            tisb: ``fraction`` 0.5 (0.35 = the authors' shipped config), ``mode`` "pool" | "anchored",
            ``pool_factor`` 5, ``fill`` "uniform" | "non_negative", ``weighting``; ``rebalance`` True (False: plain
            uniform windows), ``amplify`` True (False: no amplifier), ``amplification`` 200,
            ``amplified_key`` None (overwrite ``("next","reward")``) or a key to write amplified rewards to.

    Raises:
        ValueError: unknown ``kind``, bad sizes, or an option value out of range.
        TypeError: an option that ``kind`` does not take.
    """
    if kind not in BUFFER_KINDS:
        raise ValueError(f"unknown replay buffer kind {kind!r}; choose one of {BUFFER_KINDS}")
    unknown = set(options) - _OPTIONS[kind]
    if unknown:
        raise TypeError(f"replay buffer kind {kind!r} got unknown option(s) {sorted(unknown)}; "
                        f"it takes {sorted(_OPTIONS[kind])}")
    if int(capacity) < 1 or int(batch_size) < 1 or int(slice_len) < 1:
        raise ValueError(f"capacity, batch_size and slice_len must be >= 1, got {capacity}, {batch_size}, "
                         f"{slice_len}")
    if int(slice_len) > int(capacity):
        raise ValueError(f"slice_len {slice_len} exceeds the capacity {capacity}")
    H = int(slice_len)
    transform = None
    if kind == "uniform":
        sampler = WindowSampler(H, **options)
    elif kind == "per":
        sampler = PrioritizedWindowSampler(H, **options)
    else:
        opts = dict(options)
        rebalance = bool(opts.pop("rebalance", True))
        amplify = bool(opts.pop("amplify", True))
        factor = opts.pop("amplification", 200.0)
        out_key = opts.pop("amplified_key", None)
        if rebalance:
            sampler = TISBSampler(slice_len=H, **opts)
        else:
            bad = set(opts) - {"weighting"}
            if bad:
                raise TypeError(f"TISB options {sorted(bad)} need rebalance=True")
            sampler = WindowSampler(H, **opts)
        if amplify:
            transform = NegativeRewardAmplifier(factor, out_key=out_key)
    generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(int(capacity), device=device), sampler=sampler,
                                batch_size=int(batch_size) * H, generator=generator)
    if transform is not None:
        rb.append_transform(transform)
    return rb
