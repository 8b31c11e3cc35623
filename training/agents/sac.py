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

from .base import RunContext, TorchRLAgent, check_env, check_parts, no_value


class SACAgent(TorchRLAgent):
    action_space = "continuous"

    def __init__(self, env, run: RunContext, *, hidden, num_qvalue_nets: int, lr: float, tau: float,
                 alpha_init: float, target_entropy, loss_function: str, grad_clip_norm: float | None):
        check_env(self, env)
        check_parts(self, run)
        no_value(self, run, "torchrl's SACLoss takes the min over its Q ensemble before the value estimator, so "
                            "the variance penalty cannot be swapped in (use agent=dqn or agent=tdmpc2)")
        obs_dim, spec = env.observation_spec["observation"].shape[-1], env.action_spec
        low, high, device = spec.space.low[0], spec.space.high[0], run.device
        actor = gaussian_actor(obs_dim, low, high, hidden, device)
        qvalue = action_q(obs_dim, len(low), hidden, device)
        spec = Bounded(torch.as_tensor(low), torch.as_tensor(high), (len(low),), device=device)
        loss = SACLoss(actor, qvalue, num_qvalue_nets=int(num_qvalue_nets), loss_function=loss_function,
                       alpha_init=float(alpha_init), target_entropy=target_entropy, action_spec=spec)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=float(run.discount))
        super().__init__(loss, actor, lr, grad_clip_norm, SoftUpdate(loss, tau=float(tau)), device)
