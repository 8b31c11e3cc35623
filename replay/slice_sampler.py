"""``WindowSampler``: uniform windows of H consecutive transitions from one episode (TD-MPC2 slices).

Rows are single TED transitions appended episode by episode (see :mod:`replay`). A window of H rows starting at
storage index ``s`` covers rows ``s … s+H−1``, i.e. H actions / rewards and H+1 observations (the H observations
plus ``("next","observation")`` of the last row). A start is **valid** when all H rows lie in one *block*: a
maximal run of rows with the same ``"episode"`` id and no ``("next","done")`` before its last row, inside the
filled part ``[0, len(storage))`` of the storage (so a window never crosses an episode boundary, the write
cursor of a full circular storage, or the wrap point ``capacity−1 → 0``). Episodes shorter than H (early
terminations) have no valid start and are skipped.

The buffer's ``batch_size`` counts **rows**: it must be B·H; ``sample`` returns B windows as a flat index
``[B·H]`` ordered window by window (reshape to ``[B, H]``).

Column reads (``episode``, done) are cached and recomputed after every write (``add``/``extend`` hooks).
All bookkeeping runs on CPU; the indices are moved to the storage device by the buffer.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

__all__ = ["WindowIndex", "WindowSampler", "nested_key"]


def nested_key(key):
    """A TensorDict key from a config value (YAML lists → nested-key tuples)."""
    return tuple(key) if isinstance(key, list) else key

_STATE_FILE = "sampler_state.pt"


@dataclass
class WindowIndex:
    """Cached window bookkeeping for the current storage content (all CPU tensors).

    Attributes:
        n: number of filled rows.
        valid: [n] bool, row ``s`` is a valid window start.
        starts: [M] int64, the valid starts in ascending storage order.
        group_starts: [M] int64, the valid starts grouped by episode (a wrapped episode's two pieces merged).
        group_first: [G] int64, offset of each episode group into ``group_starts``.
        group_count: [G] int64, number of valid starts of each episode group.
        block_lo / block_hi: [n] int64, first row / one-past-last row of the block holding each row.
    """

    n: int
    valid: torch.Tensor
    starts: torch.Tensor
    group_starts: torch.Tensor
    group_first: torch.Tensor
    group_count: torch.Tensor
    block_lo: torch.Tensor
    block_hi: torch.Tensor


class WindowSampler(Sampler):
    """Uniform sampler of H-step windows that never cross an episode boundary or the storage wrap point.

    Args:
        slice_len: H, transitions per window (H+1 observations). TD-MPC2's horizon, default 3.
        episode_key: row key holding the episode id (int64, unique per episode).
        done_key: row key of the done flag; a done before a window's last row also ends the block.
        weighting: ``"window"`` (default: every valid window equally likely, so long episodes are drawn more
            often) or ``"episode"`` (the authors' and torchrl SliceSampler's scheme: an episode uniformly, with
            replacement, then a uniformly random crop inside it; oversamples short episodes).
        seed: seeds a private generator, used only when the buffer gives none (``self._rng`` is None); with
            neither, torch's global RNG is used.
    """

    requires_shared_state = False

    def __init__(self, slice_len: int = 3, *, episode_key="episode", done_key=("next", "done"),
                 weighting: Literal["window", "episode"] = "window", seed: int | None = None):
        if int(slice_len) < 1:
            raise ValueError(f"slice_len must be >= 1, got {slice_len}")
        if weighting not in ("episode", "window"):
            raise ValueError(f"weighting must be 'episode' or 'window', got {weighting!r}")
        self.slice_len = int(slice_len)
        self.episode_key = nested_key(episode_key)
        self.done_key = nested_key(done_key)
        self.weighting = weighting
        self._own_rng = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        self._cache: WindowIndex | None = None

    # ------------------------------------------------------------------ random numbers
    @property
    def generator(self) -> torch.Generator | None:
        """The generator in use: the buffer's (``_rng``), else the private seeded one, else None (global)."""
        return self._rng if self._rng is not None else self._own_rng

    def _rand(self, n: int) -> torch.Tensor:
        return torch.rand(n, generator=self.generator)

    def _randint(self, high: int, n: int) -> torch.Tensor:
        return torch.randint(high, (n,), generator=self.generator)

    # ------------------------------------------------------------------ bookkeeping
    def _invalidate(self) -> None:
        self._cache = None

    def add(self, index) -> None:
        self._invalidate()

    def extend(self, index) -> None:
        self._invalidate()

    @staticmethod
    def _column(storage: Storage, key, n: int) -> torch.Tensor:
        """Reads the first ``n`` rows of one column without materialising the other keys."""
        return storage._storage.get(key)[:n].reshape(n, -1)[:, 0].cpu()

    def _index(self, storage: Storage) -> WindowIndex:
        n = len(storage)
        if self._cache is not None and self._cache.n == n:
            return self._cache
        H = self.slice_len
        if n == 0:
            e = torch.zeros(0, dtype=torch.long)
            self._cache = WindowIndex(0, torch.zeros(0, dtype=torch.bool), e, e, e, e, e, e)
            return self._cache
        ep = self._column(storage, self.episode_key, n)
        done = self._column(storage, self.done_key, n).bool()
        # block boundary after row i when the episode id changes or row i is done
        brk = torch.ones(n, dtype=torch.bool)
        brk[:-1] = (ep[1:] != ep[:-1]) | done[:-1]
        brk[-1] = True
        ends = torch.nonzero(brk).squeeze(-1) + 1                      # one-past-last row of each block
        begins = torch.cat([ends.new_zeros(1), ends[:-1]])
        lengths = ends - begins
        block_lo = torch.repeat_interleave(begins, lengths)
        block_hi = torch.repeat_interleave(ends, lengths)
        rows = torch.arange(n)
        valid = rows + H <= block_hi
        starts = torch.nonzero(valid).squeeze(-1)
        # episode groups for the "episode" weighting: one group per block with a valid start, except that an
        # episode wrapped across the storage end (same id at row n-1 and row 0, no done at n-1) is one group.
        group_starts = starts
        if starts.numel():
            sblock = block_lo[starts]
            if (starts.numel() and block_lo[starts[0]] == 0 and block_hi[starts[-1]] == n
                    and sblock[0] != sblock[-1] and ep[0] == ep[-1] and not bool(done[-1])):
                m = int((sblock == sblock[0]).sum())
                group_starts = torch.cat([starts[m:], starts[:m]])
                sblock = torch.cat([sblock[m:], sblock[-1:].expand(m)])
            _, counts = torch.unique_consecutive(sblock, return_counts=True)
            first = torch.cumsum(counts, 0) - counts
        else:
            counts = first = starts
        self._cache = WindowIndex(n, valid, starts, group_starts, first, counts, block_lo, block_hi)
        return self._cache

    def _sampleable_count(self, storage: Storage, batch_size: int) -> int:
        return int(self._index(storage).starts.numel())

    def _num_windows(self, batch_size: int) -> int:
        if batch_size % self.slice_len:
            raise ValueError(f"batch_size {batch_size} (rows) must be a multiple of slice_len {self.slice_len}: "
                             f"pass B·H to the buffer")
        return batch_size // self.slice_len

    # ------------------------------------------------------------------ sampling
    def _draw_starts(self, idx: WindowIndex, B: int) -> torch.Tensor:
        """B uniform window starts [B] (int64) under the configured weighting."""
        if self.weighting == "window":
            return idx.starts[self._randint(idx.starts.numel(), B)]
        g = self._randint(idx.group_count.numel(), B)
        off = (self._rand(B) * idx.group_count[g]).long().clamp_max(idx.group_count[g] - 1)
        return idx.group_starts[idx.group_first[g] + off]

    def _expand(self, starts: torch.Tensor) -> torch.Tensor:
        """Window starts [B] -> flat row indices [B·H], window by window."""
        return (starts[:, None] + torch.arange(self.slice_len)).reshape(-1)

    def _check_sampleable(self, idx: WindowIndex) -> None:
        if idx.starts.numel() == 0:
            raise RuntimeError(f"no valid window of {self.slice_len} transitions in the buffer ({idx.n} rows): "
                               f"add more (longer) episodes before sampling")

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        B = self._num_windows(batch_size)
        idx = self._index(storage)
        self._check_sampleable(idx)
        return self._expand(self._draw_starts(idx, B)), {}

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        """Configuration and the private generator's state (the window cache is rebuilt from storage)."""
        return {"slice_len": self.slice_len, "weighting": self.weighting,
                "own_rng": self._own_rng.get_state() if self._own_rng is not None else None}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if int(state_dict["slice_len"]) != self.slice_len:
            raise ValueError(f"state has slice_len {state_dict['slice_len']}, sampler has {self.slice_len}")
        self.weighting = state_dict["weighting"]
        if state_dict.get("own_rng") is not None:
            if self._own_rng is None:
                self._own_rng = torch.Generator()
            self._own_rng.set_state(state_dict["own_rng"])
        self._invalidate()

    def _empty(self) -> None:
        self._invalidate()

    def dumps(self, path) -> None:
        os.makedirs(path, exist_ok=True)
        torch.save(self.state_dict(), os.path.join(path, _STATE_FILE))

    def loads(self, path) -> None:
        self.load_state_dict(torch.load(os.path.join(path, _STATE_FILE), weights_only=True))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(slice_len={self.slice_len}, weighting={self.weighting!r})"
