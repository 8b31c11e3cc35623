"""``WindowReplayBuffer``: torchrl's ``TensorDictReplayBuffer`` over window samplers (uniform, PER, TISB).

Built like torchrl's ``ReplayBuffer(storage=, sampler=, transform=)``: the ``buffer`` config group
(``conf/buffer/*.yaml``) names the buffer, its storage, its sampler and its sample-time transform as nested
``_target_`` nodes, and ``hydra.utils.instantiate`` builds them together. ``batch_size`` counts **windows** (B);
``sample()`` returns B windows of H = ``sampler.slice_len`` rows, flat [B·H].
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs.transforms import Transform

from .per import PrioritizedWindowSampler
from .slice_sampler import WindowSampler

__all__ = ["WindowReplayBuffer", "keeps_priorities", "sampled_reward_keys", "window_buffer"]


def keeps_priorities(sampler) -> bool:
    """Whether ``sampler`` draws by priorities that the learner must update (PER)."""
    return isinstance(sampler, (PrioritizedWindowSampler, PrioritizedSampler))


def sampled_reward_keys(rb, reward_key=("next", "reward")) -> list:
    """The reward entries a sample of ``rb`` carries: ``reward_key`` and every key a sample-time transform of
    ``rb.transform`` writes from one of them, in order (TISB's amplifier with an ``out_key`` beside the raw
    reward). A transform appended after these (SMiRL's :class:`~replay.AddIntrinsicReward`) reads them all."""
    keys = [reward_key]
    for t in rb.transform:
        for src, dst in zip(t.in_keys, t.out_keys):
            if src in keys and dst not in keys:
                keys.append(dst)
    return keys


class WindowReplayBuffer(TensorDictReplayBuffer):
    """B windows of H rows per sample from ``storage`` through a :class:`WindowSampler`.

    Args:
        storage: a torchrl storage (``LazyTensorStorage(capacity)``); capacity in rows (transitions).
        sampler: a window sampler; its ``slice_len`` is H.
        batch_size: B, windows per sample (the torchrl buffer's row batch size is B·H).
        transform: an optional sample-time transform (TISB's amplifier); more with ``append_transform``.
        seed: seeds the buffer's generator (sampling is reproducible; the generator is part of ``state_dict``).

    Raises:
        ValueError: B < 1, or H larger than the storage.
    """

    def __init__(self, *, storage: Storage, sampler: WindowSampler, batch_size: int,
                 transform: Transform | None = None, seed: int | None = None, priority_key: str = "td_error"):
        h, capacity = int(sampler.slice_len), int(storage.max_size)
        if int(batch_size) < 1:
            raise ValueError(f"batch_size must be >= 1 window, got {batch_size}")
        if h > capacity:
            raise ValueError(f"slice_len {h} exceeds the capacity {capacity}")
        generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        super().__init__(storage=storage, sampler=sampler, batch_size=int(batch_size) * h, generator=generator,
                         priority_key=priority_key)
        if transform is not None:
            self.append_transform(transform)

    def update_tensordict_priority(self, data: TensorDictBase) -> None:
        """Priorities from a sampled batch: ``data[priority_key]`` (|δ| written by the loss) at ``data["index"]``,
        one per window (its first row; [B, H] or flat [B·H] batches). A no-op for samplers that keep no priorities
        (torchrl's own method serves only its ``PrioritizedSampler``)."""
        if not isinstance(self.sampler, PrioritizedWindowSampler):
            return super().update_tensordict_priority(data)
        h = self.sampler.slice_len
        index = data.get("index").reshape(-1, h)[:, 0]
        priority = data.get(self.priority_key).reshape(index.shape[0], -1)[:, 0]
        self.update_priority(index, priority.detach())


def window_buffer(sampler: WindowSampler, capacity: int, batch_size: int, device="cpu", seed: int | None = None,
                  transform: Transform | None = None) -> WindowReplayBuffer:
    """The Python shortcut: ``WindowReplayBuffer`` over ``LazyTensorStorage(capacity, device)``."""
    if int(capacity) < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    return WindowReplayBuffer(storage=LazyTensorStorage(int(capacity), device=device), sampler=sampler,
                              batch_size=batch_size, transform=transform, seed=seed)
