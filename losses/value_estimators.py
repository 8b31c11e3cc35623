"""Swappable TD targets, as torchrl value estimators.

For the TD-MPC2 loss (set with ``TDMPC2Loss.make_value_estimator(estimator)``; ``conf/value/variance_penalized.yaml``
names :class:`VariancePenalizedTarget` with ``_partial_: true`` and the agent binds the world model and γ):

* :class:`LatentTDTarget` (``td``, the original): y = r + γ·(1 − terminated)·min(Q^tgt_k1, Q^tgt_k2)(z', a'),
  z' = enc(o'), a' ~ π(z'), k1 ≠ k2 two random target heads.
* :class:`VariancePenalizedTarget` (``variance_penalized``, the paper's VP-TD-MPC2): the same target with
  α·clamp(Var, 0, max_variance) subtracted **inside** the discount, Var being the unbiased variance of the decoded
  **online** Q heads (eval mode, no dropout) over an action set at z' — by default exactly the authors' code: a
  20 × 20 grid of (x, y) in the env's [0, 1]² with wait = 1, variance jointly over all K heads × 400 actions.

Both are reached through torchrl's ``ValueEstimatorBase`` interface: ``value_estimate(tensordict)`` returns y
[*B, 1] and ``forward(tensordict)`` writes it under ``value_target``. They read ``("next", "tdmpc2", "latent")``
(z', or ``("next", "observation")``, encoded when the latent is absent), ``("next", "reward")`` and
``("next", "terminated")`` (renamable with ``set_keys(latent=..., observation=..., reward=..., terminated=...)``,
each under ``"next"``), and run the world model's ``policy`` and ``q_value`` TensorDict modules at z' (keys:
:mod:`modules.world_model`).

For stock torchrl losses with a discrete Q network (DQN, double DQN, discrete CQL), which call the estimator's
``value_estimate``:

* :class:`VariancePenalizedTD0Estimator` (``value=variance_penalized_q``): TD(0) with the next state's value
  reduced by α·clamp(Var_a Q(s', a)); use it with
  ``DQNLoss(...).make_value_estimator(VariancePenalizedTD0Estimator, gamma=0.99, value_network=qnet, alpha=0.2)`` (``DiscreteCQLLoss`` alike). (SAC and continuous CQL reduce their Q ensemble
  with ``min`` *inside* the loss before calling the estimator, so a variance over heads cannot be added by
  swapping the estimator there.)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase, unravel_key_list
from torchrl.envs.utils import step_mdp
from torchrl.objectives.utils import hold_out_net
from torchrl.objectives.value import TD0Estimator, ValueEstimatorBase

from modules import draws
from modules.world_model import LATENT, OBSERVATION, Q_VALUE

VARIANCE_MODES = ("joint", "ensemble", "actions")
ALPHA, MAX_VARIANCE = 0.2, 1000.0   # the authors' penalty coefficient and variance clamp (both VP estimators)


def variance_over(values: torch.Tensor, mode: str = "joint") -> torch.Tensor:
    """Unbiased variance of Q values [K, *B, G, 1] (K heads × G actions) → [*B, 1].

    ``joint``: one variance over all K·G values (the authors' code); ``ensemble``: variance over heads, averaged
    over actions; ``actions``: variance over actions, averaged over heads.
    """
    if mode == "joint":
        return values.movedim(0, -3).flatten(-3).var(-1, unbiased=True).unsqueeze(-1)
    if mode == "ensemble":
        return values.var(0, unbiased=True).mean(-2)
    if mode == "actions":
        return values.var(-2, unbiased=True).mean(0)
    raise ValueError(f"variance mode must be one of {VARIANCE_MODES}, got {mode!r}")


class LatentTDTarget(ValueEstimatorBase):
    """TD-MPC2's target over a :class:`modules.WorldModel` (see the module docstring).

    Args:
        world_model: the model (not registered as a submodule: the loss owns it).
        gamma: discount.
        generator: the loss's generator (random heads, policy samples).
    """

    @dataclass
    class _AcceptedKeys(ValueEstimatorBase._AcceptedKeys):
        """torchrl's estimator keys (``reward``, ``terminated``, ``value_target``, ...), plus the next state's
        ``latent`` and ``observation``; ``latent``, ``observation``, ``reward`` and ``terminated`` are read under
        ``"next"``."""

        latent: NestedKey = LATENT
        observation: NestedKey = OBSERVATION

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, world_model, gamma: float = 0.9833, generator: torch.Generator | None = None):
        super().__init__(value_network=None)
        self.__dict__["world_model"] = world_model
        self.gamma = float(gamma)
        self.generator = generator

    @property
    def in_keys(self):
        keys = self.tensor_keys
        return unravel_key_list([("next", keys.latent), ("next", keys.reward), ("next", keys.terminated)])

    @property
    def out_keys(self):
        return [self.tensor_keys.value_target]

    def next_value(self, next_z: torch.Tensor) -> torch.Tensor:
        """Bootstrap value at latents [*B, Z] → [*B, 1]: min of two random target heads at (z', a' ~ π(z'))."""
        wm = self.world_model
        td = TensorDict({LATENT: next_z}, batch_size=next_z.shape[:-1])
        wm.policy(td, generator=self.generator)
        return wm.q_value(td, reduce="min", target=True, generator=self.generator).get(Q_VALUE)

    def value_estimate(self, tensordict: TensorDictBase, target_params=None, next_value=None, **kwargs):
        """y = r + γ·(1 − terminated)·next_value(z') [*B, 1], from the keys of the module docstring.

        ``next_value`` [*B, 1] replaces the bootstrap value; ``target_params`` is not taken (the target Q heads
        are the world model's).
        """
        if target_params is not None:
            raise TypeError(f"{type(self).__name__} takes no target_params: its target Q heads are the world model's")
        if kwargs:
            raise TypeError(f"{type(self).__name__}.value_estimate got unknown options {sorted(kwargs)}")
        keys = self.tensor_keys
        nxt = tensordict.get("next")
        reward, terminated = nxt.get(keys.reward), nxt.get(keys.terminated)
        if next_value is None:
            with torch.no_grad():
                z = nxt.get(keys.latent, None)
                if z is None:
                    obs = TensorDict({OBSERVATION: nxt.get(keys.observation)}, batch_size=nxt.batch_size)
                    z = self.world_model.encoder(obs).get(LATENT)
                next_value = self.next_value(z)
        return reward + self.gamma * (~terminated.bool()).to(reward.dtype) * next_value

    def forward(self, tensordict: TensorDictBase, *, params=None, target_params=None) -> TensorDictBase:
        """Write :meth:`value_estimate` under ``value_target`` (no gradients)."""
        with torch.no_grad():
            tensordict.set(self.tensor_keys.value_target, self.value_estimate(tensordict, target_params))
        return tensordict


class VariancePenalizedTarget(LatentTDTarget):
    """The paper's variance-penalised target (see the module docstring).

    Args:
        alpha: penalty coefficient α (the authors' ``penalty_coefficient`` 0.2).
        max_variance: clamp of the variance (1000).
        grid_size: G per axis; G² (x, y) actions (20 → 400, the authors' value). Cost grows with G².
        wait: value of the wait component of every grid action (1.0 = "stay": the authors' choice; 0 = moving).
        actions: ``grid`` (deterministic, the authors') or ``sample`` (G² actions drawn uniformly in the env box
            each update, wait as configured).
        variance: ``joint`` (authors'), ``ensemble`` or ``actions`` (see :func:`variance_over`).
        chunk_rows: (state, action) rows of one head evaluated at once (``None``: about 1 MB of activations, see
            :meth:`modules.QEnsemble.forward_grid`; the result does not depend on it).
        dedup: compute the penalty once per distinct next latent and gather it back (exact: it depends on z'
            alone). Under fixed-length training episodes most late-training rows are copies of a frozen goal state,
            so this removes most of the penalty's cost; ``False`` evaluates every row.
    """

    def __init__(self, world_model, gamma: float = 0.9833, generator: torch.Generator | None = None,
                 alpha: float = ALPHA, max_variance: float = MAX_VARIANCE, grid_size: int = 20, wait: float = 1.0,
                 actions: Literal["grid", "sample"] = "grid",
                 variance: Literal["joint", "ensemble", "actions"] = "joint", chunk_rows: int | None = None,
                 dedup: bool = True):
        super().__init__(world_model, gamma, generator)
        if grid_size < 1 or (grid_size < 2 and variance != "ensemble"):
            raise ValueError(f"grid_size must be >= 2 (>= 1 for variance='ensemble'), got {grid_size}")
        if actions not in ("grid", "sample"):
            raise ValueError(f"actions must be 'grid' or 'sample', got {actions!r}")
        if variance not in VARIANCE_MODES:
            raise ValueError(f"variance must be one of {VARIANCE_MODES}, got {variance!r}")
        if alpha < 0 or max_variance < 0:
            raise ValueError("alpha and max_variance must be >= 0")
        if world_model.config.action_dim != 3:
            raise ValueError("the VP grid is defined over BotEvade's (x, y, wait) action; action_dim must be 3")
        self.alpha, self.max_variance, self.grid_size = float(alpha), float(max_variance), int(grid_size)
        self.wait, self.actions, self.variance = float(wait), actions, variance
        if chunk_rows is not None and int(chunk_rows) < 1:
            raise ValueError(f"chunk_rows must be >= 1 or None, got {chunk_rows}")
        self.chunk_rows = None if chunk_rows is None else int(chunk_rows)
        self.dedup = bool(dedup)

    def action_set(self) -> torch.Tensor:
        """The G² env-space actions [G², 3] (x, y, wait), converted to the agent's action box."""
        wm, g = self.world_model, self.grid_size
        dev = wm.action_low.device
        if self.actions == "grid":
            lin = torch.linspace(0.0, 1.0, g, device=dev)
            xy = torch.stack(torch.meshgrid(lin, lin, indexing="ij"), -1).reshape(-1, 2)
        else:
            xy = draws.uniform((g * g, 2), self.generator, device=dev)
        env_actions = torch.cat([xy, xy.new_full((g * g, 1), self.wait)], -1)
        return wm.to_agent(env_actions)

    def penalty(self, next_z: torch.Tensor) -> torch.Tensor:
        """α·clamp(Var, 0, max_variance) at latents [*B, Z] → [*B, 1] (once per distinct latent with ``dedup``)."""
        wm = self.world_model
        qe = wm.q_ensemble
        lead = next_z.shape[:-1]
        flat = next_z.reshape(-1, next_z.shape[-1])
        inverse = None
        if self.dedup and flat.shape[0] > 1:
            unique, inverse = torch.unique(flat, dim=0, return_inverse=True)
            if unique.shape[0] < flat.shape[0]:
                flat = unique
            else:
                inverse = None
        was_training = qe.training
        qe.eval()  # the authors compute the target with the model in eval mode: no dropout
        try:
            values = qe.forward_grid(flat, self.action_set(), decode=wm.twohot.decode,
                                     chunk_rows=self.chunk_rows)                  # [K, U, G, 1]
        finally:
            qe.train(was_training)
        var = variance_over(values, self.variance).clamp(0.0, self.max_variance)  # [U, 1]
        if inverse is not None:
            var = var[inverse]                                                     # [B, 1]
        return self.alpha * var.reshape(*lead, 1)

    def next_value(self, next_z: torch.Tensor) -> torch.Tensor:
        return super().next_value(next_z) - self.penalty(next_z)


class VariancePenalizedTD0Estimator(TD0Estimator):
    """TD(0) for stock torchrl losses over discrete Q networks, with next value − α·clamp(Var_a Q(s', a)).

    The variance is the unbiased variance of the value network's ``action_value`` vector at the next state (over
    actions, and over heads too if the network outputs [..., K, n_actions]), computed with the target parameters
    the loss passes in as ``target_params``. Works with ``DQNLoss`` (plain and double DQN) and ``DiscreteCQLLoss``;
    torchrl 0.15's ``DiscreteCQLLoss`` passes its target parameters as ``params``, which torchrl's own TD(0)
    ignores too, so there the target (stock or penalised) is computed with the online network.
    """

    def __init__(self, *, gamma: float, value_network, alpha: float = ALPHA, max_variance: float = MAX_VARIANCE,
                 action_value_key="action_value", **kwargs):
        super().__init__(gamma=gamma, value_network=value_network, **kwargs)
        self.set_keys(value="chosen_action_value")  # what a QValueActor writes; DQNLoss may override
        self.alpha, self.max_variance, self.action_value_key = float(alpha), float(max_variance), action_value_key

    def value_estimate(self, tensordict, target_params=None, next_value=None, **kwargs):
        step_td = step_mdp(tensordict, keep_other=False)
        ctx = (hold_out_net(self.value_network) if target_params is None
               else target_params.to_module(self.value_network, preserve_module_state=False))
        with torch.no_grad(), ctx:
            self.value_network(step_td)
        av = step_td.get(self.action_value_key)
        feature_dims = av.dim() - step_td.batch_dims  # 1: [*B, n_actions]; 2: [*B, K, n_actions]
        var = av.flatten(-feature_dims).var(-1, unbiased=True)
        penalty = self.alpha * var.clamp(0.0, self.max_variance).unsqueeze(-1)
        if next_value is None:
            next_value = step_td.get(self.tensor_keys.value)
        return super().value_estimate(tensordict, next_value=next_value - penalty)
