"""``TDMPC2Loss``: TD-MPC2's joint world-model and policy objective as a torchrl ``LossModule``.

Input: a batch of B windows of H consecutive transitions, TensorDict shape [B, H], TED layout (see
:mod:`replay`): ``observation``, ``action`` (env box), ``("next", "observation")``, ``("next", "reward")``,
``("next", "terminated")``, optionally ``priority_weight`` [B, H] (PER importance weights, constant within a window; torchrl's key).

Output (all scalars): ``loss_consistency``, ``loss_reward``, ``loss_value`` — already multiplied by their
coefficients (20, 0.1, 0.1) — and ``loss_pi``, plus detached diagnostics. Gradients of ``loss_pi`` reach only
the policy prior (latents and Q heads are detached there) and the other losses never reach it (the TD target is
computed without gradients), so **one backward of the sum** gives both optimisers their gradients. Unlike the
original, the policy step therefore sees the Q heads of before this update's model step (as torchrl's
TdMpc2Loss does). The per-window TD error |mean_k Q_k(z_0, a_0) − y_0| is written into the batch under
``td_error`` ([B, H, 1], constant over a window: the priority for PER over windows), as torchrl's losses do.

Keys: every key the loss reads or writes in the batch is a field of :class:`TDMPC2Loss._AcceptedKeys`, renamed
with ``loss.set_keys(reward=("next", "reward_amplified"), ...)`` like any torchrl loss. Inside, the world model's
TensorDict modules (``action_to_agent``, ``encoder``, ``dynamics``, ``qs``, ``reward``, ``policy``, ``q_value``;
keys in :mod:`modules.world_model`) run on TensorDicts of the loss's own, so no model key reaches the batch.

The TD target y comes from the value estimator's ``value_estimate`` (:mod:`losses.value_estimators`) on a
TensorDict holding the encoded next observations, the TD-target reward and the termination flags under the
estimator's keys; the estimator is swapped with ``make_value_estimator(estimator)``, a :class:`LatentTDTarget`
instance (the ``value`` configs build one) or subclass.

Reward keys: the reward-model loss reads ``reward`` and the TD target ``target_reward`` (both
``("next", "reward")`` by default), so TISB's amplification can feed one or both. ``surprise_coef`` β > 0 adds the
paper's latent-surprise intrinsic reward −β·MSE(d(z_t, a_t), sg(z')) to the TD-target reward only (``smirl_latent``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from modules.world_model import (ACTION, ENV_ACTION, LATENT, NEXT_LATENT, OBSERVATION, POLICY_KEYS, Q_LOGITS, Q_VALUE,
                                 REWARD_LOGITS)

from .value_estimators import LatentTDTarget


class RunningScale(torch.nn.Module):
    """EMA (rate ``tau``) of the 5th–95th percentile range of Q, floored at 1; divides Q in the policy loss."""

    def __init__(self, tau: float = 0.01):
        super().__init__()
        self.tau = float(tau)
        self.register_buffer("value", torch.ones(1))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        q = torch.quantile(x.detach().float().flatten(), torch.tensor([0.05, 0.95], device=x.device))
        self.value.lerp_((q[1] - q[0]).clamp_min(1.0).reshape(1), self.tau)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x / self.value


class TDMPC2Loss(LossModule):
    """TD-MPC2 loss over a :class:`modules.WorldModel`.

    Args:
        world_model: the model.
        discount: γ (the heuristic gives 0.9833 for 300-step episodes).
        rho: temporal weight ρ^t of the H horizon terms.
        consistency_coef, reward_coef, value_coef: loss weights (20, 0.1, 0.1).
        entropy_coef: policy entropy bonus (1e-4).
        policy_q: ``avg`` (official) or ``min`` of two random detached Q heads in the policy loss.
        policy_loss: ``official`` −(β·scaled entropy + Q/S) or ``fork`` β·log π − Q/S (the authors').
        scale_tau: rate of the running Q scale.
        reward_key, target_reward_key: shortcuts for ``set_keys(reward=..., target_reward=...)``.
        surprise_coef, surprise_target: latent-surprise intrinsic reward (β, ``next`` or ``current`` latent).
        seed: seed of the loss's generator (random heads, policy samples, sampled VP actions).
    """

    @dataclass
    class _AcceptedKeys:
        """The batch keys the loss reads (and ``priority``, which it writes); rename them with ``set_keys``."""

        observation: NestedKey = "observation"
        action: NestedKey = "action"                          # in the env's action box
        next_observation: NestedKey = ("next", "observation")
        reward: NestedKey = ("next", "reward")                # reward-model target
        target_reward: NestedKey = ("next", "reward")         # reward of the TD target
        terminated: NestedKey = ("next", "terminated")
        priority_weight: NestedKey = "priority_weight"        # PER importance weights (optional)
        priority: NestedKey = "td_error"                      # written: |TD error| per window

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, world_model, discount: float = 0.9833, rho: float = 0.5, consistency_coef: float = 20.0,
                 reward_coef: float = 0.1, value_coef: float = 0.1, entropy_coef: float = 1e-4,
                 policy_q: Literal["avg", "min"] = "avg", policy_loss: Literal["official", "fork"] = "official",
                 scale_tau: float = 0.01,
                 reward_key=("next", "reward"), target_reward_key=("next", "reward"), surprise_coef: float = 0.0,
                 surprise_target: Literal["next", "current"] = "next", seed: int = 0):
        super().__init__()
        if policy_q not in ("avg", "min"):
            raise ValueError(f"policy_q must be 'avg' or 'min', got {policy_q!r}")
        if policy_loss not in ("official", "fork"):
            raise ValueError(f"policy_loss must be 'official' or 'fork', got {policy_loss!r}")
        if surprise_target not in ("next", "current"):
            raise ValueError(f"surprise_target must be 'next' or 'current', got {surprise_target!r}")
        self.world_model = world_model
        self.discount, self.rho = float(discount), float(rho)
        self.consistency_coef, self.reward_coef, self.value_coef = consistency_coef, reward_coef, value_coef
        self.entropy_coef, self.policy_q, self.policy_loss = float(entropy_coef), policy_q, policy_loss
        def key(k):                                  # YAML lists -> nested keys
            return tuple(k) if isinstance(k, list) else k

        self.set_keys(reward=key(reward_key), target_reward=key(target_reward_key))
        self.surprise_coef, self.surprise_target = float(surprise_coef), surprise_target
        self.scale = RunningScale(scale_tau)
        self.generator = torch.Generator(device=world_model.action_low.device).manual_seed(int(seed))
        self._value_estimator = None

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # the TD target reads its inputs from the loss, not from the batch

    # ------------------------------------------------------------------ value estimator
    def make_value_estimator(self, value_type=None, **hyperparams):
        """Set the TD target (torchrl's convention): a :class:`LatentTDTarget` instance (what the agent builds from
        a ``value`` node, e.g. ``VariancePenalizedTarget(world_model, gamma, generator, alpha=0.1)``), a
        :class:`LatentTDTarget` subclass (built on the loss's world model and generator with ``hyperparams``,
        ``gamma`` defaulting to the loss's discount) or ``None``: the plain :class:`LatentTDTarget`."""
        if isinstance(value_type, LatentTDTarget):
            if hyperparams:
                raise TypeError(f"options {sorted(hyperparams)} go to the estimator's constructor, not with an instance")
            self._value_estimator = value_type
            return self
        cls = LatentTDTarget if value_type is None else value_type
        if not (isinstance(cls, type) and issubclass(cls, LatentTDTarget)):
            raise TypeError(f"TDMPC2Loss.make_value_estimator takes a LatentTDTarget instance or subclass, got "
                            f"{value_type!r} (e.g. losses.VariancePenalizedTarget)")
        hyperparams.setdefault("gamma", self.discount)
        self._value_estimator = cls(self.world_model, generator=self.generator, **hyperparams)
        return self

    @property
    def value_estimator(self) -> LatentTDTarget:
        if self._value_estimator is None:
            self.make_value_estimator()
        return self._value_estimator

    # ------------------------------------------------------------------ loss
    def _weights(self, h: int, device) -> torch.Tensor:
        return self.rho ** torch.arange(h, device=device, dtype=torch.float32)

    def forward(self, batch: TensorDictBase) -> TensorDict:
        """Both parts (:meth:`model_loss`, then :meth:`actor_loss_from_latents` on its latents): one backward of
        their sum gives the model and the policy optimisers their gradients (see the module docstring)."""
        model, latents = self.model_loss(batch)
        return model.update(self.actor_loss_from_latents(latents))

    def model_loss(self, batch: TensorDictBase) -> tuple[TensorDict, torch.Tensor]:
        """The world model's terms (``loss_consistency``, ``loss_reward``, ``loss_value``, weighted, with the
        TD target's diagnostics) of a [B, H] batch, and the latent rollout z_0..z_H [B, H+1, Z] for the policy part
        (as torchrl's ``TDMPC2Loss.model_loss``). Writes the window's |TD error| under ``priority``."""
        wm = self.world_model
        if batch.batch_dims != 2:
            raise ValueError(f"TDMPC2Loss expects a [B, H] batch of windows, got batch_size {tuple(batch.shape)}")
        b, h = batch.shape
        keys, est = self.tensor_keys, self.value_estimator
        obs = batch.get(keys.observation)
        terminated = batch.get(keys.terminated)
        weight = batch.get(keys.priority_weight, None)
        weight = weight[:, 0].reshape(b) if weight is not None else None
        rho = self._weights(h, obs.device)

        # the model's TensorDict modules, on TensorDicts of the loss's own under the model's keys
        act = wm.action_to_agent(TensorDict({ENV_ACTION: batch.get(keys.action)}, [b, h]))
        action = act.get(ACTION)                                                     # [B, H, A], agent box
        with torch.no_grad():
            nxt = wm.encoder(TensorDict({OBSERVATION: batch.get(keys.next_observation)}, [b, h]))
        next_z = nxt.get(LATENT)                                                     # [B, H, Z]

        # latent rollout from the first observation, consistency with the encoded next observations
        step = wm.encoder(TensorDict({OBSERVATION: obs[:, 0]}, [b]))
        z = step.get(LATENT)
        zs, consistency = [z], 0.0
        for t in range(h):
            step.set(ACTION, action[:, t])
            z = wm.dynamics(step).get(NEXT_LATENT)
            consistency = consistency + rho[t] * (z - next_z[:, t]).pow(2).mean(-1)  # [B]
            zs.append(z)
            step.set(LATENT, z)
        zs = torch.stack(zs, 1)                                                      # [B, H+1, Z]
        _zs = zs[:, :-1]

        target_reward = batch.get(keys.target_reward)
        surprise = None
        if self.surprise_coef > 0:
            with torch.no_grad():
                ref = next_z if self.surprise_target == "next" else _zs.detach()
                surprise = (zs[:, 1:].detach() - ref).pow(2).mean(-1, keepdim=True)  # [B, H, 1]
            target_reward = target_reward - self.surprise_coef * surprise
        target = TensorDict(batch_size=[b, h])
        target.set(("next", est.tensor_keys.latent), next_z)
        target.set(("next", est.tensor_keys.reward), target_reward)
        target.set(("next", est.tensor_keys.terminated), terminated)
        with torch.no_grad():
            y = est.value_estimate(target)                                           # [B, H, 1]

        roll = TensorDict({LATENT: _zs, ACTION: action}, [b, h])
        q_logits = wm.qs(roll).get(Q_LOGITS).movedim(-2, 0)                         # [K, B, H, bins]
        r_logits = wm.reward(roll).get(REWARD_LOGITS)                                # [B, H, bins]
        reward_ce = wm.twohot.loss(r_logits, batch.get(keys.reward)).squeeze(-1)    # [B, H]
        value_ce = wm.twohot.loss(q_logits, y.unsqueeze(0).expand_as(q_logits[..., :1])).squeeze(-1)  # [K, B, H]
        per_sample = {
            "consistency": consistency / h,
            "reward": (reward_ce * rho).sum(-1) / h,
            "value": (value_ce * rho).sum(-1).mean(0) / h,
        }
        if weight is not None:
            per_sample = {k: v * weight for k, v in per_sample.items()}

        with torch.no_grad():
            q0 = wm.twohot.decode(q_logits[:, :, 0])                                # [K, B, 1]
            td_error = (q0.mean(0) - y[:, 0]).abs().squeeze(-1)                     # [B]
        batch.set(keys.priority, td_error.reshape(b, 1, 1).expand(b, h, 1).clone())
        out = TensorDict({
            "loss_consistency": self.consistency_coef * per_sample["consistency"].mean(),
            "loss_reward": self.reward_coef * per_sample["reward"].mean(),
            "loss_value": self.value_coef * per_sample["value"].mean(),
            "td_target": y.mean().detach(),
        }, batch_size=[])
        if surprise is not None:
            out["surprise"] = surprise.mean()
        return out, zs

    def actor_loss_from_latents(self, zs: torch.Tensor) -> TensorDict:
        """The policy prior's term ``loss_pi`` on the detached latents [B, H+1, Z] of :meth:`model_loss` (Q heads
        detached: its gradients reach the policy only), with the running Q scale updated."""
        wm, h = self.world_model, zs.shape[1] - 1
        pol = wm.policy(TensorDict({LATENT: zs.detach()}, zs.shape[:2]), generator=self.generator)
        q_pi = wm.q_value(pol, reduce=self.policy_q, detach=True, generator=self.generator).get(Q_VALUE)
        self.scale.update(q_pi[:, 0])                                                # [B, H+1, 1] above
        q_pi = self.scale(q_pi)
        if self.policy_loss == "official":
            pi_obj = -(self.entropy_coef * pol.get(POLICY_KEYS["scaled_entropy"]) + q_pi)
        else:
            pi_obj = self.entropy_coef * pol.get(POLICY_KEYS["log_prob"]) - q_pi
        rho_pi = self._weights(h + 1, zs.device)
        return TensorDict({
            "loss_pi": (pi_obj.squeeze(-1).mean(0) * rho_pi).mean(),
            "q_scale": self.scale.value[0].detach(),
            "pi_entropy": pol.get(POLICY_KEYS["entropy"]).mean().detach(),
            "pi_log_std": pol.get(POLICY_KEYS["log_std"]).mean().detach(),
        }, batch_size=[])
