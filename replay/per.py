"""Proportional prioritized replay (Schaul et al. 2016) in pure PyTorch (torchrl's segment trees don't load here).

Priorities live in a CPU tensor indexed by storage row; draws use ``torch.multinomial`` (with replacement) from
the buffer's generator. ``p_i = |δ_i| + ε``, ``P(i) = p_i^α / Σ_j p_j^α`` over the valid starts, importance
weights ``w_i = (N·P(i))^−β / max_j (N·P(j))^−β`` with N the number of valid starts (so the max over the buffer
is the weight of the least likely start, and w ≤ 1). β grows linearly from ``beta`` to ``beta_end`` over
``beta_steps`` steps; one step = one ``sample()`` call when ``anneal_on_sample`` (default), otherwise only explicit
``step()`` calls advance it. New rows get the maximum priority seen so far (1 initially).
"""
from __future__ import annotations

from typing import Any

import torch
from torchrl.data.replay_buffers.storages import Storage

from .slice_sampler import WindowSampler

__all__ = ["PrioritizedWindowSampler"]


class PrioritizedWindowSampler(WindowSampler):
    """PER over transitions (``slice_len=1``, model-free agents) or over H-step windows (priority per start).

    Only valid window starts (see :class:`WindowSampler`) can be drawn. The sample carries ``"priority_weight"`` [B·H]
    (the IS weight of its window, repeated over its H rows) and ``"index"`` (flat storage rows).

    ``update_priority(index, priority)``: ``priority`` holds one value per window (|δ|, e.g. the TD error of the
    window's first step; the absolute value is taken and ε added); ``index`` is either the window **starts**
    (same length as ``priority``) or the sample's flat ``"index"`` (B·H rows, H per priority, window by window;
    the first row of each window is used). Call it through ``rb.update_priority(index, priority)``.

    Args:
        slice_len: H (1 = transitions).
        alpha: priority exponent α, default 0.6.
        beta: initial IS exponent β₀, default 0.4; ``beta_end`` final value, default 1.0.
        beta_steps: steps over which β is annealed linearly; ``None`` (default): the run's number of updates, set
            with :meth:`plan_updates` before the first sample.
        eps: ε added to |δ|, default 1e-6.
        anneal_on_sample: advance β by one step per ``sample()`` call (default True).
        episode_key, done_key, seed: as in :class:`WindowSampler`.
    """

    requires_shared_state = True

    def __init__(self, slice_len: int = 1, *, alpha: float = 0.6, beta: float = 0.4, beta_end: float = 1.0,
                 beta_steps: int | None = None, eps: float = 1e-6, anneal_on_sample: bool = True,
                 episode_key="episode", done_key=("next", "done"), seed: int | None = None):
        super().__init__(slice_len, episode_key=episode_key, done_key=done_key, weighting="window", seed=seed)
        if alpha < 0:
            raise ValueError(f"PER alpha must be >= 0, got {alpha}")
        if not (0 <= beta <= 1 and 0 <= beta_end <= 1):
            raise ValueError(f"PER beta and beta_end must be within [0, 1], got {beta}, {beta_end}")
        if beta_steps is not None and int(beta_steps) < 1:
            raise ValueError(f"PER beta_steps must be >= 1 or None, got {beta_steps}")
        if not eps > 0:
            raise ValueError(f"PER eps must be > 0, got {eps}")
        self.alpha, self.beta0, self.beta_end = float(alpha), float(beta), float(beta_end)
        self.beta_steps = None if beta_steps is None else int(beta_steps)
        self.eps, self.anneal_on_sample = float(eps), bool(anneal_on_sample)
        self._priority = torch.zeros(0, dtype=torch.float64)
        self._max_priority = 1.0
        self._steps = 0

    # ------------------------------------------------------------------ β schedule
    @property
    def beta(self) -> float:
        """Current β = β₀ + (β_end − β₀)·min(1, steps / beta_steps)."""
        if self.beta_steps is None:
            raise RuntimeError("PER beta_steps is None: call plan_updates(n) with the run's number of updates first")
        return self.beta0 + (self.beta_end - self.beta0) * min(1.0, self._steps / self.beta_steps)

    def plan_updates(self, updates: int) -> None:
        """``beta_steps=None``: anneal β over ``updates`` (the run's updates: β reaches ``beta_end`` at the last);
        a set ``beta_steps`` is kept."""
        if self.beta_steps is None:
            self.beta_steps = max(1, int(updates))

    def step(self, n: int = 1) -> None:
        """Advances the β schedule by ``n`` steps (use with ``anneal_on_sample=False``, e.g. once per update)."""
        self._steps += int(n)

    @property
    def priorities(self) -> torch.Tensor:
        """Raw priorities p = |δ|+ε per storage row (float64, CPU; a view)."""
        return self._priority

    # ------------------------------------------------------------------ writes
    def _grow(self, size: int) -> None:
        if size > self._priority.numel():
            new = torch.zeros(max(size, 2 * self._priority.numel()), dtype=torch.float64)
            new[: self._priority.numel()] = self._priority
            self._priority = new

    def add(self, index) -> None:
        self.extend(torch.as_tensor(index).reshape(-1))

    def extend(self, index) -> None:
        super().extend(index)
        index = torch.as_tensor(index).reshape(-1).long().cpu()
        if index.numel():
            self._grow(int(index.max()) + 1)
            self._priority[index] = self._max_priority

    def update_priority(self, index, priority, *, storage: Storage | None = None) -> None:
        index = torch.as_tensor(index).reshape(-1).long().cpu()
        priority = torch.as_tensor(priority).detach().reshape(-1).to("cpu", torch.float64)
        if priority.numel() == 1:                       # one value for every listed row
            priority = priority.expand(index.numel())
        if index.numel() == priority.numel():
            starts = index
        elif index.numel() == self.slice_len * priority.numel():
            starts = index.view(-1, self.slice_len)[:, 0]
        else:
            raise ValueError(f"update_priority: {index.numel()} indices for {priority.numel()} priorities; pass "
                             f"window starts [B] or the flat sample index [B*{self.slice_len}] with [B] priorities")
        if not torch.isfinite(priority).all():
            raise ValueError("update_priority: priorities must be finite")
        p = priority.abs() + self.eps
        self._grow(int(starts.max()) + 1 if starts.numel() else 0)
        self._priority[starts] = p
        if p.numel():
            self._max_priority = max(self._max_priority, float(p.max()))

    # ------------------------------------------------------------------ sampling
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        B = self._num_windows(batch_size)
        idx = self._index(storage)
        self._check_sampleable(idx)
        self._grow(idx.n)
        w = self._priority[idx.starts].pow(self.alpha)
        pick = torch.multinomial(w, B, replacement=True, generator=self.generator)
        # w_i / max_j w_j = (N P_i)^-β / (N P_min)^-β = (p_i^α / min_j p_j^α)^-β
        weight = (w[pick] / w.min()).pow(-self.beta).to(torch.float32)
        if self.anneal_on_sample:
            self.step()
        starts = idx.starts[pick]
        return self._expand(starts), {"priority_weight": weight.repeat_interleave(self.slice_len)}

    def probabilities(self, storage: Storage) -> tuple[torch.Tensor, torch.Tensor]:
        """(valid starts [M], sampling probabilities P [M]) under the current priorities (for tests/logging)."""
        idx = self._index(storage)
        self._grow(idx.n)
        w = self._priority[idx.starts].pow(self.alpha)
        return idx.starts, w / w.sum()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        sd = super().state_dict()
        sd.update(priority=self._priority.clone(), max_priority=self._max_priority, steps=self._steps,
                  alpha=self.alpha, beta0=self.beta0, beta_end=self.beta_end, beta_steps=self.beta_steps,
                  eps=self.eps)
        return sd

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self._priority = state_dict["priority"].clone().to(torch.float64)
        self._max_priority = float(state_dict["max_priority"])
        self._steps = int(state_dict["steps"])
        self.alpha, self.beta0, self.beta_end = state_dict["alpha"], state_dict["beta0"], state_dict["beta_end"]
        self.beta_steps, self.eps = state_dict["beta_steps"], state_dict["eps"]

    def _empty(self) -> None:
        super()._empty()
        self._priority = torch.zeros(0, dtype=torch.float64)
        self._max_priority = 1.0

    def __repr__(self) -> str:
        beta = "unplanned" if self.beta_steps is None else f"{self.beta:.3f}"
        return (f"{type(self).__name__}(slice_len={self.slice_len}, alpha={self.alpha}, beta={beta}, "
                f"beta_steps={self.beta_steps}, eps={self.eps})")
