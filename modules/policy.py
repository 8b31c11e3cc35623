"""``PolicyPrior``: TD-MPC2's squashed-Gaussian policy over latents, used for planning proposals and TD targets."""
from __future__ import annotations

import math

import torch
from torch import nn

from . import draws
from .layers import mlp


class PolicyPrior(nn.Module):
    """z [..., Z] → the tuple :attr:`OUTPUTS`: action = tanh(μ + σ·ε) in [−1, 1]^A, then its statistics.

    log σ is squashed into [log_std_min, log_std_max] by a tanh-affine map. ``mean`` is tanh μ (the deterministic
    action), ``log_prob`` includes the tanh correction, ``entropy`` = −log_prob and ``scaled_entropy`` is the
    entropy scaled by the action dimension, as in the original's policy loss. All outputs but ``action`` are
    [..., 1] except ``mean`` and ``log_std`` ([..., A]).
    """

    OUTPUTS = ("action", "mean", "log_std", "log_prob", "entropy", "scaled_entropy")

    def __init__(self, latent_dim: int, hidden: list[int], action_dim: int, act: str = "mish",
                 log_std_min: float = -10.0, log_std_max: float = 2.0):
        super().__init__()
        self.net = mlp(latent_dim, hidden, 2 * action_dim, act)
        self.action_dim = int(action_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)

    def forward(self, z: torch.Tensor, generator: torch.Generator | None = None,
                deterministic: bool = False, noise: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
        """``noise``: the standard-normal ε to use ([..., A], drawn by the caller) instead of drawing it here."""
        mu, raw = self.net(z).float().chunk(2, dim=-1)  # fp32 head maths, also under bf16 autocast
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1)
        if deterministic:
            eps = torch.zeros_like(mu)
        elif noise is not None:
            eps = noise.to(mu.dtype)
        else:
            eps = draws.normal(mu.shape, generator, device=mu.device, dtype=mu.dtype)
        pre = mu + eps * log_std.exp()
        gauss = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1, keepdim=True)
        action = torch.tanh(pre)
        log_prob = gauss - torch.log(torch.relu(1 - action.pow(2)) + 1e-6).sum(-1, keepdim=True)
        entropy = -log_prob
        # the original's "scaled entropy": −log π · (A · log N(ε)) / (log π + 1e-8) ≈ −A · log N(ε)
        scaled_entropy = entropy * (gauss * self.action_dim) / (log_prob + 1e-8)
        return action, torch.tanh(mu), log_std, log_prob, entropy, scaled_entropy
