"""``CompiledTDMPC2Loss``: :class:`TDMPC2Loss` with its maths compiled whole by ``torch.compile`` (``agent.compile``).

Why: at the CPU preset an update is bound by per-op overhead (hundreds of small kernels, each dispatched from
Python through TensorDicts), not by arithmetic. Compiling each network alone leaves that overhead in place, and
dynamo cannot take :class:`TDMPC2Loss` whole: its TensorDict modules and seeded generators break the graph
about 20 times. So the loss runs here in two parts:

* **eager, outside the graph**: what draws from the loss's generator or runs the swappable TD target — the
  encoded next observations z' (no gradient), the estimator's bootstrap ``next_value(z')`` (the plain or the
  variance-penalised target, whichever the loss holds) and the policy loss's draws (ε [B, H+1, A], two random Q
  heads), in the same order as :class:`TDMPC2Loss` makes them, so the generator's stream is the same;
* **compiled, one graph** (:func:`loss_terms`): the latent rollout, consistency, the latent-surprise reward, the
  TD target y = r + γ·(1 − terminated)·next_value, the reward and value cross-entropies, the PER weights, the
  policy loss with its running Q scale and the per-window TD error, on the world model's tensor methods.

The outputs (keys, values to fp32 rounding) and the ``td_error`` written into the batch are those of
:class:`TDMPC2Loss`; ``tests/test_compiled_tdmpc2.py`` checks them against it. With Q-head dropout > 0 the
compiled graph draws its own dropout masks (same distribution, other values than eager). The first update
compiles (cold: about 1.5 CPU-minutes; warm, from inductor's on-disk cache, ``TORCHINDUCTOR_CACHE_DIR``: a few
seconds); ``benchmarks/compile_speed.py`` measures both and the update's gain.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from .tdmpc2 import TDMPC2Loss
from .value_estimators import LatentTDTarget


def loss_terms(wm, x: dict[str, torch.Tensor], draws: dict[str, torch.Tensor], scale: torch.Tensor, *,
               gamma: float, rho: float, coefs: tuple[float, float, float], entropy_coef: float, policy_q: str,
               policy_loss: str, scale_tau: float, surprise_coef: float, surprise_target: str) -> dict:
    """:class:`TDMPC2Loss`'s terms on plain tensors (see the module docstring) → (the loss's outputs, the running
    Q scale after this update [1], the per-window |TD error| [B])."""
    obs, next_z, weight = x["observation"], x["next_latent"], x.get("weight")
    h = obs.shape[1]
    w = rho ** torch.arange(h + 1, dtype=torch.float32, device=obs.device)
    action = wm.to_agent(x["action"])                                              # [B, H, A], agent box
    z = wm.encode(obs[:, 0])
    zs, consistency = [z], 0.0
    for t in range(h):
        z = wm.next(z, action[:, t])
        consistency = consistency + w[t] * (z - next_z[:, t]).pow(2).mean(-1)      # [B]
        zs.append(z)
    zs = torch.stack(zs, 1)                                                        # [B, H+1, Z]
    target_reward, surprise = x["target_reward"], None
    if surprise_coef > 0:
        ref = next_z if surprise_target == "next" else zs[:, :-1].detach()
        surprise = (zs[:, 1:].detach() - ref).pow(2).mean(-1, keepdim=True)        # [B, H, 1]
        target_reward = target_reward - surprise_coef * surprise
    y = (target_reward + gamma * (~x["terminated"].bool()).to(target_reward.dtype) * x["next_value"]).detach()
    q_logits = wm.q_logits(zs[:, :-1], action)                                     # [K, B, H, bins]
    reward_ce = wm.twohot.loss(wm.reward_logits(zs[:, :-1], action), x["reward"]).squeeze(-1)     # [B, H]
    value_ce = wm.twohot.loss(q_logits, y.unsqueeze(0).expand_as(q_logits[..., :1])).squeeze(-1)  # [K, B, H]
    per_sample = [consistency / h, (reward_ce * w[:h]).sum(-1) / h, (value_ce * w[:h]).sum(-1).mean(0) / h]
    if weight is not None:
        per_sample = [v * weight for v in per_sample]
    out = {key: coef * v.mean() for key, coef, v in zip(("loss_consistency", "loss_reward", "loss_value"), coefs,
                                                        per_sample)}
    out["td_target"] = y.mean()                                                    # (TDMPC2Loss's key order)
    if surprise is not None:
        out["surprise"] = surprise.mean()
    with torch.no_grad():
        q0 = wm.twohot.decode(q_logits[:, :, 0].detach())                          # [K, B, 1]
        td_error = (q0.mean(0) - y[:, 0]).abs().squeeze(-1)                        # [B]

    # the policy prior on the detached latents, Q of two random detached heads, the running Q scale
    a_pi, stats = wm.pi(zs.detach(), noise=draws["eps_pi"])
    pair = wm.twohot.decode(wm.q_logits(zs.detach(), a_pi, detach=True, heads=draws["heads_pi"]))
    q_pi = pair.min(0).values if policy_q == "min" else pair.mean(0)               # [B, H+1, 1]
    q = torch.quantile(q_pi[:, 0].detach().float().flatten(), torch.tensor([0.05, 0.95], device=obs.device))
    new_scale = scale.lerp((q[1] - q[0]).clamp_min(1.0).reshape(1), scale_tau)
    q_pi = q_pi / new_scale
    if policy_loss == "official":
        pi_obj = -(entropy_coef * stats["scaled_entropy"] + q_pi)
    else:
        pi_obj = entropy_coef * stats["log_prob"] - q_pi
    out["loss_pi"] = (pi_obj.squeeze(-1).mean(0) * w).mean()
    out["q_scale"] = new_scale[0]
    out["pi_entropy"] = stats["entropy"].mean().detach()
    out["pi_log_std"] = stats["log_std"].mean().detach()
    return out, new_scale, td_error


class CompiledTDMPC2Loss:
    """Call like the :class:`TDMPC2Loss` it wraps (same batch keys, outputs and generator); ``compile=False``
    runs the same two parts eagerly (what the cheap tests compare with the loss)."""

    def __init__(self, loss: TDMPC2Loss, compile: bool = True):
        self.loss = loss
        self.terms = torch.compile(loss_terms) if compile else loss_terms

    def __call__(self, batch: TensorDictBase) -> TensorDict:
        loss, wm = self.loss, self.loss.world_model
        if batch.batch_dims != 2:
            raise ValueError(f"TDMPC2Loss expects a [B, H] batch of windows, got batch_size {tuple(batch.shape)}")
        keys, est, g = loss.tensor_keys, loss.value_estimator, loss.generator
        if type(est).value_estimate is not LatentTDTarget.value_estimate:
            raise TypeError(f"agent.compile takes TD targets that change only next_value (td, variance_penalized); "
                            f"{type(est).__name__} overrides value_estimate")
        b, h = batch.shape
        with torch.no_grad():     # eager: the target's inputs and the generator's draws, in TDMPC2Loss's order
            next_z = wm.encode(batch.get(keys.next_observation))
            next_value = est.next_value(next_z)
            draws = {"eps_pi": torch.randn((b, h + 1, wm.config.action_dim), generator=g, device=g.device),
                     "heads_pi": torch.randperm(wm.config.num_q, generator=g, device=g.device)[:2]}
        weight = batch.get(keys.priority_weight, None)
        x = {"observation": batch.get(keys.observation), "action": batch.get(keys.action), "next_latent": next_z,
             "next_value": next_value, "reward": batch.get(keys.reward), "terminated": batch.get(keys.terminated),
             "target_reward": batch.get(keys.target_reward)}
        if weight is not None:
            x["weight"] = weight[:, 0].reshape(b)
        options = {"gamma": est.gamma, "rho": loss.rho, "entropy_coef": loss.entropy_coef,
                   "coefs": (loss.consistency_coef, loss.reward_coef, loss.value_coef), "policy_q": loss.policy_q,
                   "policy_loss": loss.policy_loss, "scale_tau": loss.scale.tau, "surprise_coef": loss.surprise_coef,
                   "surprise_target": loss.surprise_target}
        out, new_scale, td_error = self.terms(wm, x, draws, loss.scale.value, **options)
        with torch.no_grad():
            loss.scale.value.copy_(new_scale)
        batch.set(keys.priority, td_error.reshape(b, 1, 1).expand(b, h, 1).clone())
        return TensorDict(out, batch_size=[])
