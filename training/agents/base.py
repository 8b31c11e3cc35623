"""The agent contract of the training loop, and ``TorchRLAgent``: a stock torchrl loss behind it.

An agent is anything with

* ``act(td, explore=True)``: write ``"action"`` into the batched env TensorDict (exploring while collecting);
* ``eval_policy(mpc=True, seed=None)``: a context manager yielding a deterministic policy callable for
  :func:`cellworld.trajectory.record_episodes` (it restores the agent's acting state afterwards; ``seed`` seeds
  any draw the policy makes, e.g. MPPI's samples, so an evaluation depends on the weights and its seeds only);
* ``update(batch)`` → ``(metrics: dict[str, float], priority: Tensor[B] | None)`` on a [B, H] window batch,
  ``priority`` = |δ| per window (PER adds ε), also left in the batch under ``"td_error"`` for
  ``rb.update_tensordict_priority(batch)`` (torchrl's route);
* ``slice_len`` (H, transitions per replay window), ``offline`` (trained from a fixed dataset),
  ``state_dict()`` / ``load_state_dict()`` (everything needed to resume exactly);
* ``check_buffer(rb)``: raise ``ValueError`` with the reason if it cannot learn from the built replay buffer (e.g.
  a sampler that keeps priorities when its loss writes no TD error); value targets and intrinsic rewards it cannot
  take are refused, with the reason, by its constructor (it checks the built objects, not option names);
* a constructor ``Agent(env, run, **options)``: ``env`` gives the specs, ``run`` is the :class:`RunContext` and the
  options are the keys of its ``conf/agent`` file (typed by the schema :func:`training.configs.schema_of` derives
  from this signature);
  ``agent._target_`` names the class and :func:`training.setup.make_agent` builds it with ``hydra.utils.instantiate``.

``TorchRLAgent`` implements it for one torchrl ``LossModule`` with one (fused) Adam optimiser over all of the loss's
parameters (Adam is per-parameter, so this equals one optimiser per network at equal learning rates), optional
gradient-norm clipping and a target-network updater: the thin wrapper whose overhead the speed benchmark measures
against a minimal hand-written loop (``benchmarks/baselines_speed.py``).
"""
from __future__ import annotations

import contextlib
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ValueEstimators
from torchrl.objectives.value import TD0Estimator

from replay import keeps_priorities


class RunContext:
    """What an agent is built with besides its own options (assembled by :func:`training.setup.make_agent`).

    Args:
        discount: γ.
        seed: the run's seed (each agent derives its generators' seeds from it).
        device: where the networks live.
        total_steps: the run's length (env steps; updates for offline agents).
        value: the ``value`` node: an estimator class with its options bound (``functools.partial``; the agent
            binds its model and γ), or ``None`` (``value=td``: the loss's own TD target).
        intrinsic: the ``intrinsic`` group's reward (:mod:`training.intrinsic`).
        model: the ``model`` group as ``model(obs_dim=...) -> modules.ModelConfig`` (TD-MPC2's world model).
        offline_data: a ``data`` node was given (offline agents need one).

    (A plain class, not a dataclass: ``hydra.utils.instantiate`` would read a dataclass keyword as a config.)
    """

    def __init__(self, discount: float, seed: int, device: torch.device, total_steps: int, value: Any = None,
                 intrinsic: Any = None, model: Any = None, offline_data: bool = False):
        self.discount, self.seed, self.device, self.total_steps = float(discount), int(seed), device, int(total_steps)
        self.value, self.intrinsic, self.model, self.offline_data = value, intrinsic, model, bool(offline_data)


def check_env(agent, env) -> None:
    """The env's action space is the agent's (a discrete action spec has ``n`` cells)."""
    space = "discrete" if getattr(env.action_spec, "dtype", None) == torch.int64 else "continuous"
    if space != agent.action_space:
        raise ValueError(f"{type(agent).__name__} acts in the {agent.action_space} action space; use "
                         f"env.action={agent.action_space}")


def check_parts(agent, run: RunContext) -> None:
    """Refuse what this agent cannot take: a latent surprise without a latent model, an env transform on fixed
    data, an offline agent without data."""
    if agent.offline and not run.offline_data:
        raise ValueError(f"{type(agent).__name__} learns offline: choose a dataset, e.g. data=mice "
                         "(data.paths=[<episode files or folders>])")
    if run.intrinsic.surprise_coef > 0 and not getattr(agent, "latent_model", False):
        raise ValueError(f"{type(run.intrinsic).__name__} adds TD-MPC2's latent surprise; {type(agent).__name__} "
                         "has no latent model (use intrinsic=smirl, or agent=tdmpc2)")
    if agent.offline and run.intrinsic.env_transform() is not None:
        raise ValueError(f"{type(agent).__name__} learns from fixed data: {type(run.intrinsic).__name__} is an env "
                         "transform and cannot change it (use intrinsic=none)")


def no_value(agent, run: RunContext, why: str) -> None:
    """Refuse a swapped-in value target (``run.value`` set) for a loss that cannot take one, with ``why``."""
    if run.value is not None:
        raise ValueError(f"{type(agent).__name__} cannot take the value target {run.value.func.__name__}: {why}; "
                         "use value=td")


def q_value_estimator(loss, run: RunContext) -> None:
    """The TD target of a stock Q-learning loss (DQN, discrete CQL): torchrl's TD(0) (``value=td``) or the value
    node's torchrl estimator, bound to the loss's Q network and γ."""
    if run.value is None:
        loss.make_value_estimator(ValueEstimators.TD0, gamma=float(run.discount))
        return
    cls = run.value.func
    if not (isinstance(cls, type) and issubclass(cls, TD0Estimator)):
        raise ValueError(f"a Q-learning loss takes a torchrl TD(0) estimator over its Q network; {cls.__name__} "
                         "is TD-MPC2's (it needs a world model): use value=variance_penalized_q for the variance "
                         "penalty over the discrete actions")
    loss.make_value_estimator(cls, gamma=float(run.discount), value_network=loss.value_network, **run.value.keywords)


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
    writes_td_error = True    # its loss writes "td_error" (the priority of PER)
    td_error_squared = False  # the loss writes δ² under "td_error" (DQN, discrete CQL, discrete IQL): PER takes √

    def __init__(self, loss, actor, lr: float, grad_clip_norm: float | None = None, updater=None, device="cpu"):
        self.device = torch.device(device)
        self.loss, self.actor, self.updater = loss, actor, updater
        self.params = [p for p in loss.parameters() if p.requires_grad]
        self.optim = torch.optim.Adam(self.params, lr=float(lr), fused=True)  # one kernel for all parameters
        self.grad_clip_norm = None if grad_clip_norm is None else float(grad_clip_norm)

    def check_buffer(self, rb) -> None:
        """Refuse a buffer this agent cannot learn from: windows of another length, priorities it never updates."""
        if rb.sampler.slice_len != self.slice_len:
            raise ValueError(f"the buffer draws windows of {rb.sampler.slice_len} transitions; "
                             f"{type(self).__name__} learns from {self.slice_len} (buffer.sampler.slice_len)")
        if keeps_priorities(rb.sampler) and not self.writes_td_error:
            raise ValueError(f"{type(rb.sampler).__name__} keeps priorities, but {type(self).__name__}'s loss writes "
                             "no TD error to update them (use buffer=uniform)")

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
    def eval_policy(self, mpc: bool = True, seed: int | None = None):
        """The deterministic policy (``mpc`` and ``seed`` are ignored: model-free agents do not plan or draw)."""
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
        priority = self.priority(batch)
        if priority is not None:     # |δ| in the batch, where the buffer's update_tensordict_priority reads it
            batch.set("td_error", priority)
        return metrics, priority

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
