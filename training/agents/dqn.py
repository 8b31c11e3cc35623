"""``DQNAgent``: (double) DQN (torchrl ``DQNLoss``) on the discrete free-cell action, with ε-greedy exploration.

Defaults (``conf/agent/dqn.yaml``) are the authors' stable-baselines3 script plus its library defaults (docs/PAPER.md
§Model-free baselines): MLP [64, 64], Adam 1e-4, batch 32, replay 1e6, 100 random steps, one update per env step,
γ 0.99, Huber loss, gradient norm 10, target copy every 10 000 updates, ε 1 → 0.05 linearly over the first 10 % of
``total_steps`` env steps. Double DQN is on (this project's choice; SB3's DQN is plain: ``agent.double_dqn=false``).
``value=variance_penalized_q`` swaps in :class:`losses.VariancePenalizedTD0Estimator` (next value
− α·clamp(Var_a Q_target(s′, a), 0, max_variance)); TD-MPC2's ``value=variance_penalized`` is refused here.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.objectives import DQNLoss, HardUpdate

from modules.model_free import discrete_q

from .base import RunContext, TorchRLAgent, check_env, check_parts, q_value_estimator


class EpsilonGreedy:
    """ε-greedy over ``num_actions`` with ε linear from ``start`` to ``end`` over ``steps`` env steps (seeded)."""

    def __init__(self, num_actions: int, start: float = 1.0, end: float = 0.05, steps: int = 10_000, seed: int = 0,
                 device="cpu"):
        self.num_actions, self.start, self.end, self.steps = int(num_actions), float(start), float(end), int(steps)
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        self.env_steps = 0

    @property
    def epsilon(self) -> float:
        frac = min(1.0, self.env_steps / max(1, self.steps))
        return self.start + frac * (self.end - self.start)

    def __call__(self, greedy: torch.Tensor) -> torch.Tensor:
        g, n = self.generator, greedy.shape[0]
        explore = torch.rand(n, generator=g, device=greedy.device) < self.epsilon
        random = torch.randint(self.num_actions, (n,), generator=g, device=greedy.device)
        self.env_steps += n
        return torch.where(explore, random, greedy)

    def state_dict(self) -> dict:
        return {"env_steps": self.env_steps, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.env_steps = int(state["env_steps"])
        self.generator.set_state(state["generator"])


class DiscreteQAgent(TorchRLAgent):
    """Shared acting of Q-learning agents: greedy over ``action_value``, ε-greedy while exploring."""

    action_space = "discrete"
    td_error_squared = True

    def __init__(self, loss, qnet, lr, grad_clip_norm, updater, explorer: EpsilonGreedy | None, device):
        super().__init__(loss, qnet, lr, grad_clip_norm, updater, device)
        self.explorer = explorer

    @torch.no_grad()
    def act(self, td: TensorDictBase, explore: bool = True) -> TensorDictBase:
        self.actor(td)
        if explore and self.explorer is not None:
            td.set("action", self.explorer(td.get("action")))
        return td

    def state_dict(self) -> dict:
        state = super().state_dict()
        if self.explorer is not None:
            state["explorer"] = self.explorer.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        if self.explorer is not None:
            self.explorer.load_state_dict(state["explorer"])


class DQNAgent(DiscreteQAgent):
    def __init__(self, env, run: RunContext, *, hidden, lr: float, double_dqn: bool, loss_function: str,
                 grad_clip_norm: float | None, target_update: int, eps_start: float, eps_end: float,
                 eps_fraction: float):
        check_env(self, env)
        check_parts(self, run)
        obs_dim, num_actions = env.observation_spec["observation"].shape[-1], env.action_spec.n
        qnet = discrete_q(obs_dim, num_actions, hidden, run.device)
        loss = DQNLoss(qnet, double_dqn=bool(double_dqn), delay_value=True, action_space="categorical",
                       loss_function=loss_function)
        q_value_estimator(loss, run)
        updater = HardUpdate(loss, value_network_update_interval=int(target_update))
        eps_steps = int(float(eps_fraction) * int(run.total_steps))  # ε anneals over the first eps_fraction of the run
        super().__init__(loss, qnet, lr, grad_clip_norm, updater,
                         EpsilonGreedy(num_actions, eps_start, eps_end, eps_steps, run.seed + 4, run.device),
                         run.device)
