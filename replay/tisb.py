"""TISB (Trauma-Inspired Safety Buffer, docs/PAPER.md §TISB) as two independent, composable pieces.

* :class:`TISBSampler` rebalances each batch so that a set fraction of its windows contain a negative reward
  (a puff). A window is **negative** when any of its H rewards ``("next","reward")`` is < 0.
* :class:`NegativeRewardAmplifier` is a replay-buffer transform that multiplies every negative reward of the
  **sampled** batch by ``factor`` (×200 in the paper); the stored data keep the raw env rewards.

Use either alone or both (``conf/buffer/tisb.yaml`` names both: ``buffer.sampler`` and ``buffer.transform``).
"""
from __future__ import annotations

from typing import Any, Literal

import torch
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs.transforms import Transform

from .slice_sampler import WindowIndex, WindowSampler, nested_key

__all__ = ["NegativeRewardAmplifier", "TISBSampler"]


class TISBSampler(WindowSampler):
    """Window sampler giving each batch a share ``fraction`` of windows with a negative reward.

    Modes:
        ``"pool"`` — the authors' PTSDBuffer2 procedure: (1) a candidate pool of ``pool_factor``·B uniform windows
        (base weighting, with replacement); (2) split into negative / non-negative windows; (3) neg_count =
        int(B·f), non_neg_count = B − neg_count; (4) draw each group without replacement; when a group is short,
        take all of it and top up from the other group with an *independent* draw without replacement (so a
        window can appear twice in a batch); (5) concatenate and shuffle. The achieved share is capped near
        min(f, pool_factor·p), p = share of negative windows in storage.

        ``"anchored"`` — exact count: int(B·f) windows anchored on a negative transition (uniform over the
        negative rows that lie in a block of ≥ H rows) placed at a uniformly random position inside the window,
        the window clipped to its episode block; the other B − int(B·f) windows come from ``fill``:
        ``"uniform"`` (plain windows, so the share is ≈ f + (1−f)·p) or ``"non_negative"`` (windows without a
        negative reward, so the share is exactly int(B·f)/B whenever negative and non-negative windows exist).
        Falls back to uniform windows when the buffer holds no usable negative transition.

    The achieved negative share of every batch is returned as ``info["negative_share"]`` (a float tensor; the
    TensorDictReplayBuffer writes it into the sample, broadcast to [B·H]) and kept in ``last_negative_share``.

    Args:
        fraction: f in [0, 1]. Default 0.5 (the paper's text); the authors' shipped config uses 0.35.
        mode: ``"pool"`` (default) or ``"anchored"``.
        pool_factor: candidate pool size in batches (pool mode), default 5, must be >= 1.
        fill: anchored mode only, ``"uniform"`` (default) or ``"non_negative"``.
        reward_key: row key of the reward, default ``("next","reward")``.
        weighting: ``"window"`` (default: every valid window equally likely; one transition for H = 1) or
            ``"episode"`` (the authors' release: an episode, then a crop; oversamples short episodes).
        slice_len, episode_key, done_key, seed: as in :class:`WindowSampler`.
    """

    def __init__(self, fraction: float = 0.5, mode: Literal["pool", "anchored"] = "pool", *, pool_factor: int = 5,
                 fill: Literal["uniform", "non_negative"] = "uniform", reward_key=("next", "reward"),
                 slice_len: int = 3, episode_key="episode", done_key=("next", "done"),
                 weighting: Literal["window", "episode"] = "window", seed: int | None = None):
        super().__init__(slice_len, episode_key=episode_key, done_key=done_key, weighting=weighting, seed=seed)
        fraction = float(fraction)
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"TISB fraction must be within [0, 1], got {fraction}")
        if mode not in ("pool", "anchored"):
            raise ValueError(f"TISB mode must be 'pool' or 'anchored', got {mode!r}")
        if int(pool_factor) < 1:
            raise ValueError(f"TISB pool_factor must be >= 1, got {pool_factor}")
        if fill not in ("uniform", "non_negative"):
            raise ValueError(f"TISB fill must be 'uniform' or 'non_negative', got {fill!r}")
        self.fraction, self.mode, self.pool_factor, self.fill = fraction, mode, int(pool_factor), fill
        self.reward_key = nested_key(reward_key)
        self.last_negative_share: float = float("nan")
        self._neg_cache: tuple[int, torch.Tensor, torch.Tensor] | None = None

    def _invalidate(self) -> None:
        super()._invalidate()
        self._neg_cache = None

    def _negatives(self, storage: Storage, idx: WindowIndex) -> tuple[torch.Tensor, torch.Tensor]:
        """(neg_row [n] bool: reward < 0, neg_window [n] bool: valid start whose window has a negative reward)."""
        if self._neg_cache is not None and self._neg_cache[0] == idx.n:
            return self._neg_cache[1], self._neg_cache[2]
        n, H = idx.n, self.slice_len
        neg_row = self._column(storage, self.reward_key, n) < 0
        csum = torch.zeros(n + H, dtype=torch.long)
        csum[1:n + 1] = torch.cumsum(neg_row.long(), 0)
        csum[n + 1:] = csum[n]
        neg_win = ((csum[H:H + n] - csum[:n]) > 0) & idx.valid
        self._neg_cache = (n, neg_row, neg_win)
        return neg_row, neg_win

    def _pick(self, cand: torch.Tensor, k: int) -> torch.Tensor:
        """k of the candidates without replacement (k <= len(cand))."""
        return cand[torch.randperm(cand.numel(), generator=self.generator)[:k]]

    def _sample_pool(self, idx: WindowIndex, neg_win: torch.Tensor, B: int) -> torch.Tensor:
        pool = self._draw_starts(idx, self.pool_factor * B)
        is_neg = neg_win[pool]
        negs, poss = pool[is_neg], pool[~is_neg]
        neg_count = int(B * self.fraction)
        pos_count = B - neg_count
        take_neg, take_pos = min(neg_count, negs.numel()), min(pos_count, poss.numel())
        parts = [self._pick(negs, take_neg), self._pick(poss, take_pos)]
        if take_neg < neg_count:                       # too few negatives: independent top-up from the others
            parts.append(self._pick(poss, neg_count - take_neg))
        if take_pos < pos_count:                       # too few non-negatives: top up from the negatives
            parts.append(self._pick(negs, pos_count - take_pos))
        out = torch.cat(parts)
        return out[torch.randperm(out.numel(), generator=self.generator)]

    def _sample_anchored(self, idx: WindowIndex, neg_row: torch.Tensor, neg_win: torch.Tensor,
                         B: int) -> torch.Tensor:
        H = self.slice_len
        anchors = torch.nonzero(neg_row & (idx.block_hi - idx.block_lo >= H)).squeeze(-1)
        k = int(B * self.fraction) if anchors.numel() else 0
        if k:
            j = anchors[self._randint(anchors.numel(), k)]
            pos = self._randint(H, k)                                   # anchor's position inside the window
            lo, hi = idx.block_lo[j], idx.block_hi[j] - H
            anchored = torch.minimum(torch.maximum(j - pos, lo), hi)
        else:
            anchored = idx.starts.new_zeros(0)
        rest = B - k
        if self.fill == "non_negative":
            cand = torch.nonzero(idx.valid & ~neg_win).squeeze(-1)
            others = cand[self._randint(cand.numel(), rest)] if cand.numel() else self._draw_starts(idx, rest)
        else:
            others = self._draw_starts(idx, rest)
        out = torch.cat([anchored, others])
        return out[torch.randperm(B, generator=self.generator)]

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        B = self._num_windows(batch_size)
        idx = self._index(storage)
        self._check_sampleable(idx)
        neg_row, neg_win = self._negatives(storage, idx)
        if self.mode == "pool":
            starts = self._sample_pool(idx, neg_win, B)
        else:
            starts = self._sample_anchored(idx, neg_row, neg_win, B)
        share = neg_win[starts].float().mean()
        self.last_negative_share = float(share)
        return self._expand(starts), {"negative_share": share}

    def state_dict(self) -> dict[str, Any]:
        sd = super().state_dict()
        sd.update(fraction=self.fraction, mode=self.mode, pool_factor=self.pool_factor, fill=self.fill)
        return sd

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self.fraction, self.mode = float(state_dict["fraction"]), state_dict["mode"]
        self.pool_factor, self.fill = int(state_dict["pool_factor"]), state_dict["fill"]

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(fraction={self.fraction}, mode={self.mode!r}, slice_len={self.slice_len}, "
                f"pool_factor={self.pool_factor}, fill={self.fill!r}, weighting={self.weighting!r})")


class NegativeRewardAmplifier(Transform):
    """Replay-buffer transform: every reward < 0 in the **sampled** batch is multiplied by ``factor``.

    Append it with ``rb.append_transform(NegativeRewardAmplifier())``: it runs on each sampled batch (a copy),
    so the storage keeps the raw env rewards (−1 per puff); positive and zero rewards are unchanged. In the
    paper a puff becomes −200, and the same amplified reward feeds the reward-model loss and the TD target.

    Args:
        factor: multiplier of negative rewards, default 200 (must be > 0 so that negatives stay negative).
        in_key: reward key, default ``("next","reward")``.
        out_key: where to write; ``None`` (default) overwrites ``in_key`` in the sample; give e.g.
            ``("next","reward_amplified")`` to keep the raw reward beside it, so that a loss can use the
            amplified rewards only for its TD target or only for its reward model.
    """

    def __init__(self, factor: float = 200.0, in_key=("next", "reward"), out_key=None):
        in_key, out_key = nested_key(in_key), nested_key(out_key)
        factor = float(factor)
        if not factor > 0:
            raise ValueError(f"amplification factor must be > 0, got {factor}")
        super().__init__(in_keys=[in_key], out_keys=[in_key if out_key is None else out_key])
        self.factor = factor

    def _apply_transform(self, reward: torch.Tensor) -> torch.Tensor:
        return torch.where(reward < 0, reward * self.factor, reward)

    def _inv_call(self, tensordict):
        return tensordict                                   # writes are stored unchanged

    def extra_repr(self) -> str:
        return f"factor={self.factor}, in_key={self.in_keys[0]}, out_key={self.out_keys[0]}"
