"""``SegmentWriter``: turns the batched env's step-by-step transitions into contiguous replay segments.

The N envs step in lockstep, so their transitions arrive interleaved. The writer keeps each env's current
segment in a preallocated [N, segment_len] TensorDict and appends it to the replay buffer, contiguously and with a
fresh ``"episode"`` id, when the env's episode ends or the segment is full (so data reach the buffer before long
episodes end; a window never spans two segments, which drops H−1 windows per ``segment_len`` steps).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "terminated"),
        ("next", "truncated"), ("next", "done"))


class SegmentWriter:
    def __init__(self, num_envs: int, segment_len: int, replay_buffer, device="cpu", extra_keys=()):
        if segment_len < 1:
            raise ValueError(f"segment_len must be >= 1, got {segment_len}")
        self.num_envs, self.segment_len, self.rb = int(num_envs), int(segment_len), replay_buffer
        self.keys = KEYS + tuple(extra_keys)  # e.g. ("next", "smirl_bonus")
        self.device = torch.device(device)
        self.buffer: TensorDictBase | None = None
        self.fill = torch.zeros(self.num_envs, dtype=torch.long)
        self.next_id = 0
        self.rows_written = 0

    def add(self, td: TensorDictBase) -> int:
        """Add one batched step (the td returned by ``env.step``: root keys + ``"next"``). Returns rows written."""
        step = td.select(*self.keys).to(self.device)
        if self.buffer is None:
            self.buffer = step.unsqueeze(1).expand(self.num_envs, self.segment_len).clone().zero_()
        rows = torch.arange(self.num_envs)
        self.buffer[rows, self.fill] = step
        self.fill += 1
        done = td.get(("next", "done")).reshape(self.num_envs).cpu()
        flush = (done | (self.fill >= self.segment_len)).nonzero().flatten()
        if flush.numel() == 0:
            return 0
        lengths = self.fill[flush]
        # the flushed envs' segments, back to back in env order, each with a fresh id: one write to the buffer
        env_idx = flush.repeat_interleave(lengths)
        step_idx = torch.cat([torch.arange(int(n)) for n in lengths])
        segs = self.buffer[env_idx, step_idx].clone()
        ids = self.next_id + torch.arange(flush.numel()).repeat_interleave(lengths)
        segs.set("episode", ids.to(self.device))
        self.rb.extend(segs)
        self.next_id += flush.numel()
        self.fill[flush] = 0
        written = segs.shape[0]
        self.rows_written += written
        return written

    def state_dict(self) -> dict:
        return {"buffer": None if self.buffer is None else self.buffer.to_dict(), "fill": self.fill.clone(),
                "next_id": self.next_id, "rows_written": self.rows_written}

    def load_state_dict(self, state: dict) -> None:
        self.buffer = None if state["buffer"] is None else TensorDict(
            state["buffer"], batch_size=[self.num_envs, self.segment_len], device=self.device)
        self.fill = state["fill"].clone()
        self.next_id, self.rows_written = int(state["next_id"]), int(state["rows_written"])
