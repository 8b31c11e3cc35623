"""Building blocks of the TD-MPC2 networks: activations, NormedLinear MLPs, SimNorm and the original's init."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class MishComposed(nn.Module):
    """Mish written as x·tanh(softplus(x)): same values as ``nn.Mish``, ≈2× faster on the CPU torch build."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.tanh(F.softplus(x))


# "mish" is computed as x·tanh(softplus(x)) (the same function as nn.Mish, faster forward and backward on CPU);
# "mish_builtin" is torch's kernel.
ACTIVATIONS = {"mish": MishComposed, "mish_builtin": nn.Mish, "silu": nn.SiLU, "relu": nn.ReLU, "elu": nn.ELU}


def activation(name: str) -> nn.Module:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; choose one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]()


class SimNorm(nn.Module):
    """Simplicial normalisation: softmax within consecutive groups of ``dim`` features (TD-MPC2's latent)."""

    def __init__(self, dim: int = 8):
        super().__init__()
        self.dim = int(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # exp / sum written out: torch's softmax kernel is ~4x slower on CPU for rows of only 8 elements;
        # in fp32 under bf16 autocast (modules.precision)
        g = x.float().view(*x.shape[:-1], -1, self.dim)
        e = (g - g.amax(-1, keepdim=True).detach()).exp()
        return (e / e.sum(-1, keepdim=True)).view(x.shape)

    def extra_repr(self) -> str:
        return f"dim={self.dim}"


class NormedLinear(nn.Sequential):
    """Linear → optional Dropout → LayerNorm → activation (the original's hidden layer)."""

    def __init__(self, in_features: int, out_features: int, act: nn.Module, dropout: float = 0.0):
        layers = [nn.Linear(in_features, out_features)]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        super().__init__(*layers, nn.LayerNorm(out_features), act)


def mlp(in_dim: int, hidden: list[int], out_dim: int, act: str = "mish", out_act: nn.Module | None = None,
        dropout: float = 0.0) -> nn.Sequential:
    """NormedLinear hidden layers, then a plain Linear (or a NormedLinear with ``out_act``, e.g. SimNorm).

    ``dropout`` applies after the first linear layer only, as in the original's Q heads.
    """
    dims = [in_dim, *hidden]
    layers = [NormedLinear(dims[i], dims[i + 1], activation(act), dropout if i == 0 else 0.0)
              for i in range(len(hidden))]
    layers.append(NormedLinear(dims[-1], out_dim, out_act) if out_act is not None else nn.Linear(dims[-1], out_dim))
    return nn.Sequential(*layers)


def init_weights(module: nn.Module) -> None:
    """The original's init: every Linear weight truncated-normal with std 0.02, biases 0."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def zero_last_layer(seq: nn.Sequential) -> None:
    """Zero the output layer's weights (reward and Q heads), so initial predictions decode to exactly 0."""
    last = seq[-1]
    lin = last if isinstance(last, nn.Linear) else last[0]
    nn.init.zeros_(lin.weight)
    if lin.bias is not None:
        nn.init.zeros_(lin.bias)
