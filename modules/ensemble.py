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

from . import draws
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

    def _params(self, heads: torch.Tensor | None, detach: bool):
        """(weights, biases, LayerNorm gains, LayerNorm biases) of the selected heads, optionally detached."""
        groups = (self.weights, self.biases, self.ln_weights, self.ln_biases)
        out = []
        for group in groups:
            ps = [p if heads is None else p.index_select(0, heads) for p in group]
            out.append([p.detach() for p in ps] if detach else ps)
        return out

    def _layers(self, h: torch.Tensor, params) -> torch.Tensor:
        """Layers after the first linear, applied to its output h [K, M, features]."""
        ws, bs, gs, betas = params
        n = len(ws)
        for i in range(n):
            if i > 0:
                h = torch.baddbmm(bs[i], h, ws[i])
            if i < n - 1:
                if i == 0 and self.dropout > 0 and self.training and not self.is_target:
                    h = draws.dropout(h, self.dropout)
                h = self.act(F.layer_norm(h, h.shape[-1:]) * gs[i] + betas[i])
        return h

    def forward(self, x: torch.Tensor, detach: bool = False, heads: torch.Tensor | None = None) -> torch.Tensor:
        """x [..., in] (shared by all heads) → logits [K, ..., out].

        ``detach`` cuts the gradient to the parameters; ``heads`` (indices) evaluates only those heads → [k, ...]
        (e.g. the two random heads of a TD target: 2/5 of the work, same values).
        """
        lead = x.shape[:-1]
        params = self._params(heads, detach)
        k = self.num_heads if heads is None else heads.numel()
        flat = x.reshape(1, -1, x.shape[-1]).expand(k, -1, -1)
        h = self._layers(torch.baddbmm(params[1][0], flat, params[0][0]), params)
        return h.reshape(k, *lead, h.shape[-1])

    @torch.no_grad()
    def forward_grid(self, z: torch.Tensor, actions: torch.Tensor, decode=None,
                     chunk_rows: int | None = None) -> torch.Tensor:
        """Q logits of every state z [B, Z] with every action of a shared set [G, A] → [K, B, G, out].

        Equals ``forward(cat(z_b, a_g))`` for all pairs (up to float rounding), without gradients (a target-side
        evaluation). ``decode`` (e.g. ``TwoHot.decode``: logits [M, out] → [M, d]) is applied chunk by chunk, so
        only its output [K, B, G, d] is returned and the logits are never all held at once.

        The first layer is linear in [z; a], so its z-part is computed once per state and its a-part once per
        action. The rest runs head by head (2-D matmuls, LayerNorm with its gain and bias in one kernel) over
        chunks of whole states of about ``chunk_rows`` (state, action) rows each; the default, about 1 MB of
        activations, stays in a CPU core's L2 cache. The result does not depend on the chunking.
        """
        if z.dim() != 2 or actions.dim() != 2:
            raise ValueError(f"forward_grid takes z [B, Z] and actions [G, A], got {tuple(z.shape)}, "
                             f"{tuple(actions.shape)}")
        zdim, (bsz, g) = z.shape[-1], (z.shape[0], actions.shape[0])
        if bsz == 0 or g == 0:
            raise ValueError("forward_grid needs at least one state and one action")
        ws, bs, gs, betas = self._params(None, True)
        k, hid = self.num_heads, ws[0].shape[-1]
        if chunk_rows is None:
            chunk_rows = (1 << 18) // max(w.shape[-1] for w in ws)          # 2**18 floats = 1 MB per activation
        step = max(1, int(chunk_rows) // g)                                  # states per chunk
        hz = torch.matmul(z.unsqueeze(0), ws[0][:, :zdim])                   # [K, B, h]
        ha = torch.matmul(actions.unsqueeze(0), ws[0][:, zdim:]) + bs[0]     # [K, G, h]
        drop = self.dropout > 0 and self.training and not self.is_target
        n_lin = len(ws)
        out = None
        buf = z.new_empty(min(step, bsz), g, hid)
        for head in range(k):
            w, b = [x[head] for x in ws], [x[head, 0] for x in bs]                    # this head's layers
            gain, shift = [x[head, 0] for x in gs], [x[head, 0] for x in betas]
            hz_k, ha_k = hz[head].unsqueeze(1), ha[head].unsqueeze(0)
            for i in range(0, bsz, step):
                n = min(step, bsz - i)
                h = torch.add(hz_k[i:i + n], ha_k, out=buf[:n]).view(n * g, hid)
                for j in range(n_lin):
                    if j > 0:
                        h = torch.addmm(b[j], h, w[j])
                    if j < n_lin - 1:
                        if j == 0 and drop:
                            h = draws.dropout(h, self.dropout)
                        h = self.act(F.layer_norm(h, h.shape[-1:], gain[j], shift[j]))
                res = h if decode is None else decode(h)
                if out is None:
                    out = res.new_empty(k, bsz, g, res.shape[-1])
                out[head, i:i + n] = res.view(n, g, -1)
        return out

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


