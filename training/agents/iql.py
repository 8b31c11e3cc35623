"""``IQLAgent``: discrete implicit Q-learning (torchrl ``DiscreteIQLLoss``) — the paper's "mouse policy".

Defaults (``conf/agent/iql.yaml``) are the authors' Cellworld_Offline script (docs/PAPER.md §Offline RL): twin Q heads
over the 295 cell actions, a V network and a categorical actor, MLPs [256, 256], γ 0.99, expectile 0.8,
advantage temperature 100 with weights clipped at 100 (inside the torchrl loss), Adam 3e-4, batch 256, hard
target copy every 10 updates, gradient norm 100.
"""
from __future__ import annotations

from torchrl.objectives import DiscreteIQLLoss, HardUpdate, ValueEstimators

from modules.model_free import categorical_actor, discrete_q_vector, state_value

from .base import RunContext, check_env, check_parts, no_value
from .offline import OfflineAgent


class IQLAgent(OfflineAgent):
    td_error_squared = True

    def __init__(self, env, run: RunContext, *, hidden, lr: float, expectile: float, temperature: float,
                 num_qvalue_nets: int, loss_function: str, target_update: int, grad_clip_norm: float | None):
        check_env(self, env)
        check_parts(self, run)
        no_value(self, run, "IQL's value target is its expectile V network")
        obs_dim, num_actions, device = env.observation_spec["observation"].shape[-1], env.action_spec.n, run.device
        actor = categorical_actor(obs_dim, num_actions, hidden, device=device)
        loss = DiscreteIQLLoss(actor, discrete_q_vector(obs_dim, num_actions, hidden, device),
                               state_value(obs_dim, hidden, device), action_space="categorical",
                               num_qvalue_nets=int(num_qvalue_nets), expectile=float(expectile),
                               temperature=float(temperature), loss_function=loss_function)
        loss.make_value_estimator(ValueEstimators.TD0, gamma=float(run.discount))
        super().__init__(loss, actor, lr, grad_clip_norm,
                         HardUpdate(loss, value_network_update_interval=int(target_update)), device)
