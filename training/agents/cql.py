"""``CQLAgent``: discrete conservative Q-learning (torchrl ``DiscreteCQLLoss``) on the cell actions.

docs/PAPER.md §Offline RL: the authors' discrete CQL settings are not documented, so the defaults
(``conf/agent/cql.yaml``) are TorchRL's discrete-CQL example: MLP [256, 256], Adam 1e-3, batch 256, γ 0.99,
Polyak target (τ = 0.005), CQL weight 1 (the loss's ``loss_cql`` term, log-sum-exp Q minus data Q).
``value=variance_penalized`` works as for DQN.
"""
from __future__ import annotations

from torchrl.objectives import DiscreteCQLLoss, SoftUpdate

from modules.model_free import discrete_q

from .dqn import make_td0
from .offline import OfflineAgent


class CQLAgent(OfflineAgent):
    values = ("td", "variance_penalized")
    td_error_squared = True

    def __init__(self, obs_dim: int, num_actions: int, hidden=(256, 256), lr: float = 1e-3, tau: float = 0.005,
                 loss_function: str = "l2", grad_clip_norm: float | None = None, discount: float = 0.99,
                 value: dict | None = None, device="cpu"):
        qnet = discrete_q(obs_dim, num_actions, hidden, device)
        loss = DiscreteCQLLoss(qnet, action_space="categorical", delay_value=True, loss_function=loss_function)
        make_td0(loss, value or {"name": "td"}, discount)
        super().__init__(loss, qnet, lr, grad_clip_norm, SoftUpdate(loss, tau=float(tau)), device)

    @classmethod
    def from_config(cls, cfg: dict, env, device) -> "CQLAgent":
        a = cfg["agent"]
        return cls(env.observation_spec["observation"].shape[-1], env.action_spec.n, hidden=a["hidden"], lr=a["lr"],
                   tau=a["tau"], loss_function=a["loss_function"], grad_clip_norm=a.get("grad_clip_norm"),
                   discount=cfg["discount"], value=cfg["value"], device=device)
