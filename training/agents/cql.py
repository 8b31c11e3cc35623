"""``CQLAgent``: discrete conservative Q-learning (torchrl ``DiscreteCQLLoss``) on the cell actions.

docs/PAPER.md §Offline RL: the authors' discrete CQL settings are not documented, so the defaults
(``conf/agent/cql.yaml``) are TorchRL's discrete-CQL example: MLP [256, 256], Adam 1e-3, batch 256, γ 0.99,
Polyak target (τ = 0.005), CQL weight 1 (the loss's ``loss_cql`` term, log-sum-exp Q minus data Q).
``value=variance_penalized_q`` works as for DQN.
"""
from __future__ import annotations

from torchrl.objectives import DiscreteCQLLoss, SoftUpdate

from modules.model_free import discrete_q

from .base import RunContext, check_env, check_parts, q_value_estimator
from .offline import OfflineAgent


class CQLAgent(OfflineAgent):
    td_error_squared = True

    def __init__(self, env, run: RunContext, *, hidden, lr: float, tau: float, loss_function: str,
                 grad_clip_norm: float | None):
        check_env(self, env)
        check_parts(self, run)
        obs_dim, num_actions, device = env.observation_spec["observation"].shape[-1], env.action_spec.n, run.device
        qnet = discrete_q(obs_dim, num_actions, hidden, device)
        loss = DiscreteCQLLoss(qnet, action_space="categorical", delay_value=True, loss_function=loss_function)
        q_value_estimator(loss, run)
        super().__init__(loss, qnet, lr, grad_clip_norm, SoftUpdate(loss, tau=float(tau)), device)
