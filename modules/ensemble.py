"""``QEnsemble``: K Q-heads evaluated in one batched call (one ``baddbmm`` per layer).

Each head is the original's Q network: concat(z, a) → NormedLinear(mlp_dim, dropout after the first linear only)
→ NormedLinear(mlp_dim) → Linear(num_bins), with its own LayerNorm parameters. The parameters of all heads are
stacked along a leading K dimension; on CPU this is faster than ``torch.vmap`` over ``from_modules``.
"""
from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from .layers import activation


class QEnsemble(nn.Module):
    """K stacked MLP heads. ``forward(x [..., in]) -> [K, ..., out]`` (logits of every head).

    Args:
        in_dim: input features (latent_dim + action_dim).
        hidden: hidden widths (the original: [mlp_dim, mlp_dim]).
        out_dim: output features (num_bins).
        num_heads: K (num_q).
        act: activation name (see :mod:`modules.layers`).
        dropout: dropout probability after the first linear layer (training mode only).
    """

    def __init__(self, in_dim: int, hidden: list[int], out_dim: int, num_heads: int = 5, act: str = "mish",
                 dropout: float = 0.0):
        super().__init__()
        if num_heads < 2:
            raise ValueError(f"the TD target needs at least 2 Q heads, got num_q={num_heads}")
        self.num_heads, self.dropout = int(num_heads), float(dropout)
        self.is_target = False  # a target copy never uses dropout, even when its parent is in train mode
        dims = [in_dim, *hidden, out_dim]
        k = self.num_heads
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.ln_weights = nn.ParameterList()
        self.ln_biases = nn.ParameterList()
        for i in range(len(dims) - 1):
            w = torch.empty(k, dims[i], dims[i + 1])
            nn.init.trunc_normal_(w, std=0.02)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(torch.zeros(k, 1, dims[i + 1])))
            if i < len(dims) - 2:
                self.ln_weights.append(nn.Parameter(torch.ones(k, 1, dims[i + 1])))
                self.ln_biases.append(nn.Parameter(torch.zeros(k, 1, dims[i + 1])))
        nn.init.zeros_(self.weights[-1])  # initial Q predictions decode to exactly 0
        self.act = activation(act)

    def _hidden(self, h: torch.Tensor, i: int, detach: bool) -> torch.Tensor:
        g, b = self.ln_weights[i], self.ln_biases[i]
        if detach:
            g, b = g.detach(), b.detach()
        h = F.layer_norm(h, h.shape[-1:]) * g + b
        return self.act(h)

    def _layers(self, h: torch.Tensor, start: int, detach: bool) -> torch.Tensor:
        """Apply layers ``start..`` to [K, M, features] activations (the pre-activation of layer ``start`` given)."""
        n = len(self.weights)
        for i in range(start, n):
            if i > start:
                w, b = self.weights[i], self.biases[i]
                if detach:
                    w, b = w.detach(), b.detach()
                h = torch.baddbmm(b, h, w)
            if i < n - 1:
                if i == 0 and self.dropout > 0 and self.training and not self.is_target:
                    h = F.dropout(h, self.dropout, training=True)
                h = self._hidden(h, i, detach)
        return h

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """x [..., in] (shared by all heads) → logits [K, ..., out]. ``detach`` cuts the gradient to the parameters."""
        lead = x.shape[:-1]
        w, b = self.weights[0], self.biases[0]
        if detach:
            w, b = w.detach(), b.detach()
        flat = x.reshape(1, -1, x.shape[-1]).expand(self.num_heads, -1, -1)
        h = self._layers(torch.baddbmm(b, flat, w), 0, detach)
        return h.reshape(self.num_heads, *lead, h.shape[-1])

    def forward_grid(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q logits of every state z [B, Z] with every action of a shared set [G, A] → [K, B, G, out].

        The first layer is linear in [z; a], so its z-part is computed once per state and its a-part once per
        action; the result equals ``forward(cat(z_b, a_g))`` for all pairs (up to float rounding).
        """
        zdim = z.shape[-1]
        w = self.weights[0]
        hz = torch.matmul(z.unsqueeze(0), w[:, :zdim])                  # [K, B, h]
        ha = torch.matmul(actions.unsqueeze(0), w[:, zdim:]) + self.biases[0]  # [K, G, h]
        h = (hz.unsqueeze(2) + ha.unsqueeze(1))                         # [K, B, G, h]
        k, bsz, g, hid = h.shape
        out = self._layers(h.reshape(k, bsz * g, hid), 0, False)
        return out.reshape(k, bsz, g, -1)

    @torch.no_grad()
    def soft_update_(self, source: "QEnsemble", tau: float) -> None:
        """Polyak update towards ``source``: θ ← (1 − τ)·θ + τ·θ_source."""
        for p, q in zip(self.parameters(), source.parameters()):
            p.lerp_(q, tau)

    def make_target(self) -> "QEnsemble":
        """A frozen copy for the target network (eval mode, no gradients)."""
        target = copy.deepcopy(self).eval()
        target.is_target = True
        target.requires_grad_(False)
        return target

    def extra_repr(self) -> str:
        dims = [self.weights[0].shape[1]] + [w.shape[2] for w in self.weights]
        return f"heads={self.num_heads}, dims={dims}, dropout={self.dropout}"


