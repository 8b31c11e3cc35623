"""Symlog two-hot regression (TD-MPC2's reward and value heads).

A scalar ``x`` is mapped to ``symlog(x) = sign(x)·log(1+|x|)``, clamped to [vmin, vmax] and encoded as a two-hot
distribution over ``num_bins`` equally spaced bins; heads output logits over those bins, trained with soft
cross-entropy, and decode as ``symexp(softmax(logits) · bins)``. With the defaults (101 bins on [−10, 10],
bin size 0.2) this covers |x| up to e¹⁰ ≈ 22k. ``num_bins`` = 1 means plain symlog regression, 0 plain regression.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class TwoHot(nn.Module):
    """Encoder/decoder between scalars [..., 1] and bin logits [..., num_bins]."""

    def __init__(self, num_bins: int = 101, vmin: float = -10.0, vmax: float = 10.0):
        super().__init__()
        if num_bins < 0 or num_bins == 2:
            raise ValueError(f"num_bins must be 0, 1 or >= 3, got {num_bins}")
        self.num_bins, self.vmin, self.vmax = int(num_bins), float(vmin), float(vmax)
        self.bin_size = (vmax - vmin) / (num_bins - 1) if num_bins > 1 else 0.0
        self.register_buffer("bins", torch.linspace(vmin, vmax, max(num_bins, 1)), persistent=False)

    @property
    def out_dim(self) -> int:
        return max(self.num_bins, 1)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Scalars [..., 1] → two-hot target distribution [..., num_bins] (or the regression target)."""
        if self.num_bins == 0:
            return x
        if self.num_bins == 1:
            return symlog(x)
        x = symlog(x).clamp(self.vmin, self.vmax).squeeze(-1)
        pos = (x - self.vmin) / self.bin_size
        lo = pos.floor().long().clamp(0, self.num_bins - 1)
        frac = (pos - lo).unsqueeze(-1)
        out = x.new_zeros(*x.shape, self.num_bins)  # (new_zeros: batched under torch.vmap, like x)
        out.scatter_(-1, lo.unsqueeze(-1), 1 - frac)
        out.scatter_add_(-1, (lo + 1).clamp(max=self.num_bins - 1).unsqueeze(-1), frac)
        return out

    def decode(self, logits: torch.Tensor) -> torch.Tensor:
        """Logits [..., num_bins] → scalars [..., 1] (fp32 whatever the logits' dtype)."""
        logits = logits.float()
        if self.num_bins == 0:
            return logits
        if self.num_bins == 1:
            return symexp(logits)
        return symexp((F.softmax(logits, dim=-1) * self.bins).sum(-1, keepdim=True))

    def loss(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Soft cross-entropy between logits [..., num_bins] and scalar targets [..., 1] → [..., 1] (fp32)."""
        logits, target = logits.float(), target.float()
        if self.num_bins == 0:
            return F.mse_loss(logits, target, reduction="none")
        if self.num_bins == 1:
            return F.mse_loss(logits, symlog(target), reduction="none")
        return -(self.encode(target) * F.log_softmax(logits, dim=-1)).sum(-1, keepdim=True)
