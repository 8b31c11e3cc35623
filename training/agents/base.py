"""The agent contract of the training loop, and ``TorchRLAgent``: a stock torchrl loss behind it.

An agent is anything with

* ``act(td, explore=True)``: write ``"action"`` into the batched env TensorDict (exploring while collecting);
* ``eval_policy(mpc=True)``: a context manager yielding a deterministic policy callable for
  :func:`cellworld.trajectory.record_episodes` (it restores the agent's acting state afterwards);
* ``update(batch)`` → ``(metrics: dict[str, float], priority: Tensor[B] | None)`` on a [B, H] window batch,
  ``priority`` = |δ| per window (PER adds ε);
* ``slice_len`` (H, transitions per replay window), ``offline`` (trained from a fixed dataset),
  ``state_dict()`` / ``load_state_dict()`` (everything needed to resume exactly);
* class attributes ``name`` (its ``agent.name``), ``action_space`` (``"continuous"`` | ``"discrete"``), ``buffers``,
  ``values`` and ``intrinsics`` (the ``buffer.kind``, ``value.name`` and ``intrinsic.name`` choices it supports;
  checked at start-up by :func:`training.setup.validate`);
* a constructor ``Agent(env, run, **options)``: ``env`` gives the specs, ``run`` is the :class:`RunContext` and the
  options are the keys of its ``conf/agent`` file (typed by its schema in :mod:`training.agents.configs`);
  ``agent._target_`` names the class and :func:`training.setup.make_agent` builds it with ``hydra.utils.instantiate``.

``TorchRLAgent`` implements it for one torchrl ``LossModule`` with one (fused) Adam optimiser over all of the loss's
parameters (Adam is per-parameter, so this equals one optimiser per network at equal learning rates), optional
gradient-norm clipping and a target-network updater: the thin wrapper whose overhead the speed benchmark measures
against a minimal hand-written loop (``benchmarks/baselines_speed.py``).
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type


@dataclass
class RunContext:
    """What an agent is built with besides its own options (assembled by :func:`training.setup.make_agent`).

    Args:
        discount: γ.
        seed: the run's seed (each agent derives its generators' seeds from it).
        device: where the networks live.
        total_steps: the run's length (env steps; updates for offline agents).
        value: the ``value`` group's target (:class:`losses.value_estimators.TDTarget` or ``VariancePenalty``).
        intrinsic: the ``intrinsic`` group's reward (:mod:`training.intrinsic`).
        model: the ``model`` group as ``model(obs_dim=...) -> modules.ModelConfig`` (TD-MPC2's world model).
        reward_key, target_reward_key: the replay keys of the reward-model target and of the TD target's reward
            (TISB's ``amplified_key`` where ``buffer.amplify_targets`` routes it).
    """

    discount: float
    seed: int
    device: torch.device
    total_steps: int
    value: Any
    intrinsic: Any
    model: Any = None
    reward_key: tuple = ("next", "reward")
    target_reward_key: tuple = ("next", "reward")


class TorchRLAgent:
    """One torchrl loss + Adam + target updater. Subclasses build ``loss``/``actor`` and set the class attributes.

    Args:
        loss: a torchrl ``LossModule``; every output key starting with ``loss_`` (or ``"loss"``) is minimised.
        actor: the module that acts (writes ``"action"``); sampled while exploring, deterministic otherwise.
        lr: Adam learning rate.
        grad_clip_norm: max gradient norm over all parameters (``None``: no clipping).
        updater: a torchrl ``TargetNetUpdater`` (``SoftUpdate`` / ``HardUpdate``) stepped after every update.
        device: where the networks live.
    """

    slice_len = 1
    offline = False
    action_space = "continuous"
    buffers = ("uniform", "per", "tisb")
    values = ("td",)
    intrinsics = ("none", "smirl")
    td_error_squared = False  # the loss writes δ² under "td_error" (DQN, discrete CQL, discrete IQL): PER takes √

    def __init__(self, loss, actor, lr: float, grad_clip_norm: float | None = None, updater=None, device="cpu"):
        self.device = torch.device(device)
        self.loss, self.actor, self.updater = loss, actor, updater
        self.params = [p for p in loss.parameters() if p.requires_grad]
        self.optim = torch.optim.Adam(self.params, lr=float(lr), fused=True)  # one kernel for all parameters
        self.grad_clip_norm = None if grad_clip_norm is None else float(grad_clip_norm)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, td: TensorDictBase, explore: bool = True) -> TensorDictBase:
        with set_exploration_type(ExplorationType.RANDOM if explore else ExplorationType.DETERMINISTIC):
            self.actor(td)
        return td.set("action", self.to_env_action(td.get("action")))

    def to_env_action(self, action: torch.Tensor) -> torch.Tensor:
        """The actor's action in the env's format (identity; BC's one-hot → cell index)."""
        return action

    @torch.no_grad()
    def policy_actions(self, td: TensorDictBase, samples: int) -> torch.Tensor:
        """``samples`` draws of the learned policy per state, [S, samples, *action] in the env's format: the
        actor sampled as a distribution, without exploration schedules (Q agents: the greedy action)."""
        rep = td.select(*self.actor.in_keys, strict=False).expand(int(samples), *td.shape).reshape(-1).clone()
        with set_exploration_type(ExplorationType.RANDOM):
            self.actor(rep)
        action = self.to_env_action(rep.get("action"))
        return action.reshape(int(samples), *td.shape, *action.shape[1:]).transpose(0, 1)

    @torch.no_grad()
    def policy_probs(self, td: TensorDictBase) -> torch.Tensor | None:
        """π(·|s) [S, n] for categorical actors (softmax of ``logits``), else ``None``."""
        if "logits" not in self.actor.out_keys:
            return None
        return self.actor(td.select(*self.actor.in_keys, strict=False).clone()).get("logits").softmax(-1)

    @contextlib.contextmanager
    def eval_policy(self, mpc: bool = True):
        """The deterministic policy (``mpc`` is ignored: model-free agents do not plan)."""
        yield lambda td: self.act(td, explore=False)

    # ------------------------------------------------------------------ learning
    def update(self, batch: TensorDictBase) -> tuple[dict[str, float], torch.Tensor | None]:
        out = self.loss(batch)
        total = sum(v for k, v in out.items() if k == "loss" or k.startswith("loss_"))
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        metrics = {}
        if self.grad_clip_norm is not None:
            metrics["grad_norm"] = float(torch.nn.utils.clip_grad_norm_(self.params, self.grad_clip_norm))
        self.optim.step()
        if self.updater is not None:
            self.updater.step()
        metrics.update({k: float(v.detach().mean()) for k, v in out.items() if v.numel() == 1})
        metrics["loss_total"] = float(total.detach())
        return metrics, self.priority(batch)

    def priority(self, batch: TensorDictBase) -> torch.Tensor | None:
        """|δ| per transition [B] from the loss's ``"td_error"`` (None when the loss writes none, e.g. BC).

        torchrl writes δ² for DQN / discrete CQL / discrete IQL and |δ| for SAC; critic ensembles are reduced by
        torchrl with the max over critics, so for SAC and IQL this is the largest critic's |δ|."""
        td_error = batch.get("td_error", None)
        if td_error is None:
            return None
        err = td_error.detach().reshape(batch.shape[0], -1).float()
        return (err.clamp_min(0).sqrt() if self.td_error_squared else err.abs()).mean(-1)

    def state_dict(self) -> dict:
        state = {"loss": self.loss.state_dict(), "optim": self.optim.state_dict()}
        if hasattr(self.updater, "counter"):
            state["updater_counter"] = self.updater.counter  # HardUpdate's steps since the last copy
        return state

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        if "updater_counter" in state:
            self.updater.counter = state["updater_counter"]
