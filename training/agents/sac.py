"""``SACAgent``: soft actor-critic (torchrl ``SACLoss``) on the continuous (x, y, wait) action.

Defaults (``conf/agent/sac.yaml``) are the authors' stable-baselines3 script (docs/PAPER.md §Model-free baselines): MLPs
[256, 256], Adam 3e-4, batch 256, replay 1e5, 100 random steps, one update per env step, γ 0.99, τ 0.005, automatic
entropy (target −dim A), episodes ending at the goal.
"""
from __future__ import annotations

import torch
from torchrl.data import Bounded
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from modules.model_free import action_q, gaussian_actor

from .base import TorchRLAgent


class SACAgent(TorchRLAgent):
    action_space = "continuous"
    values = ("td",)  # SACLoss reduces its Q ensemble with min before the estimator (docs/DEPENDENCIES.md §torchrl)

    def __init__(self, obs_dim: int, low, high, hidden=(256, 256), num_qvalue_nets: int = 2, lr: float = 3e-4,
                 tau: float = 0.005, alpha_init: float = 1.0, target_entropy="auto", loss_function: str = "l2",
                 grad_clip_norm: float | None = None, discount: float = 0.99, device="cpu"):
        actor = gaussian_actor(obs_dim, low, high, hidden, device)
        qvalue = action_q(obs_dim, len(low), hidden, device)
        spec = Bounded(torch.as_tensor(low), torch.as_tensor(high), (len(low),), device=device)
        loss = SACLoss(actor, qvalue, num_qvalue_nets=int(num_qvalue_nets), loss_function=loss_function,
                       alpha_init=float(alpha_init), target_entropy=target_entropy, action_spec=spec)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=float(discount))
        super().__init__(loss, actor, lr, grad_clip_norm, SoftUpdate(loss, tau=float(tau)), device)

    @classmethod
    def from_config(cls, cfg: dict, env, device) -> "SACAgent":
        a, spec = cfg["agent"], env.action_spec
        return cls(env.observation_spec["observation"].shape[-1], spec.space.low[0], spec.space.high[0],
                   hidden=a["hidden"], num_qvalue_nets=a["num_qvalue_nets"], lr=a["lr"], tau=a["tau"],
                   alpha_init=a["alpha_init"], target_entropy=a["target_entropy"], loss_function=a["loss_function"],
                   grad_clip_norm=a.get("grad_clip_norm"), discount=cfg["discount"], device=device)
