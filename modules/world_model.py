"""``WorldModel``: TD-MPC2's implicit world model (encoder, latent dynamics, reward, policy prior, Q ensemble).

**TensorDict keys.** Every component is a ``TensorDictModule``; the agent acts and learns through them. The
model's own keys live under ``"tdmpc2"``; ``observation`` and ``action`` are the env's (batch dims ``*B``):

* ``encoder``: ``observation`` [*B, obs] → ``("tdmpc2", "latent")`` z [*B, Z] (MLP → SimNorm);
* ``dynamics``: ``("tdmpc2", "latent")``, ``("tdmpc2", "action")`` [*B, A] → ``("tdmpc2", "next_latent")``
  [*B, Z] (MLP on concat(z, a) → SimNorm);
* ``reward``: latent, ``("tdmpc2", "action")`` → ``("tdmpc2", "reward_logits")`` [*B, bins];
* ``policy`` (:class:`PolicyPrior`): latent → ``("tdmpc2", "action")``, ``("tdmpc2", "action_mean")`` [*B, A],
  ``("tdmpc2", "log_std")`` [*B, A], ``("tdmpc2", "log_prob")``, ``("tdmpc2", "entropy")``,
  ``("tdmpc2", "scaled_entropy")`` [*B, 1]; call options ``generator``, ``deterministic``;
* ``qs``: latent, ``("tdmpc2", "action")`` → ``("tdmpc2", "q_logits")`` [*B, K, bins] (all K online heads);
* ``q_value``: latent, ``("tdmpc2", "action")`` → ``("tdmpc2", "q_value")`` [*B, 1] (:meth:`q`: decoded, two
  random heads reduced; call options ``reduce``, ``target``, ``detach``, ``generator``);
* ``action_to_env``: ``("tdmpc2", "action")`` → ``action`` (:meth:`to_env`); ``action_to_agent``: the inverse
  (:meth:`to_agent`).

``("tdmpc2", "action")`` is always in the **agent's** action box and ``action`` always in the **env's**. The key
names are this module's constants (``LATENT``, ``ACTION``, ...); ``docs/TD_MPC2.md`` §TensorDict keys has them as
a table, which ``tests/test_tdmpc2_agent.py`` checks against the modules.

The planner's candidate rollouts (samples × horizon × iterations network calls per plan) call the same networks
through the tensor methods below, which skip the TensorDict bookkeeping (tens of µs per call).

**Action space.** The networks work in the agent's action box; :meth:`to_env` / :meth:`to_agent` convert to and
from the env's box [low, high] (BotEvade: [0, 1]³). ``action_space="symmetric"`` (default) maps the env box
affinely onto [−1, 1] (so the wait threshold 0.5 becomes 0); ``"unit"`` reproduces the authors' fork, which works
in [0, 1] directly (planner samples clamped to [0, 1], policy-prior actions used unclamped).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from . import draws
from .ensemble import QEnsemble
from .layers import SimNorm, init_weights, mlp, zero_last_layer
from .policy import PolicyPrior
from .twohot import TwoHot

OBSERVATION = "observation"              # env observation [*B, obs]
ENV_ACTION = "action"                    # action in the env's box [*B, A]
LATENT = ("tdmpc2", "latent")            # z [*B, Z]
ACTION = ("tdmpc2", "action")            # action in the agent's box [*B, A]
NEXT_LATENT = ("tdmpc2", "next_latent")  # d(z, a) [*B, Z]
REWARD_LOGITS = ("tdmpc2", "reward_logits")
Q_LOGITS = ("tdmpc2", "q_logits")        # [*B, K, bins]
Q_VALUE = ("tdmpc2", "q_value")          # decoded, reduced over heads [*B, 1]
POLICY_KEYS = {"action": ACTION, "mean": ("tdmpc2", "action_mean"), "log_std": ("tdmpc2", "log_std"),
               "log_prob": ("tdmpc2", "log_prob"), "entropy": ("tdmpc2", "entropy"),
               "scaled_entropy": ("tdmpc2", "scaled_entropy")}  # PolicyPrior.OUTPUTS -> keys


@dataclass
class ModelConfig:
    """Sizes and choices of the world model (defaults: the authors' "5M" model, TD-MPC2 size 5)."""

    obs_dim: int = 10
    action_dim: int = 3
    latent_dim: int = 512
    enc_dim: int = 256
    num_enc_layers: int = 2
    mlp_dim: int = 512
    num_q: int = 5
    dropout: float = 0.01
    simnorm_dim: int = 8
    num_bins: int = 101
    vmin: float = -10.0
    vmax: float = 10.0
    activation: str = "mish"
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    action_space: str = "symmetric"

    #: option → (least, greatest): sizes beyond these are typos or crafted (1e12 would be a raw allocation error)
    RANGES = {"latent_dim": (1, 65536), "enc_dim": (1, 65536), "mlp_dim": (1, 65536), "num_enc_layers": (1, 64),
              "num_q": (1, 64), "simnorm_dim": (1, 65536), "num_bins": (0, 100_000)}   # 0: scalar regression (TwoHot)

    def __post_init__(self):
        for name, (lo, hi) in self.RANGES.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ValueError(f"model.{name}={v!r} is outside its allowed range: an integer in [{lo}, {hi}]")
        if self.latent_dim % self.simnorm_dim:
            raise ValueError(f"latent_dim={self.latent_dim} must be divisible by simnorm_dim={self.simnorm_dim}")
        if self.action_space not in ("symmetric", "unit"):
            raise ValueError(f"action_space must be 'symmetric' or 'unit', got {self.action_space!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")

    @classmethod
    def from_kwargs(cls, **kwargs) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise TypeError(f"unknown model option(s) {unknown}; known: {sorted(known)}")
        return cls(**kwargs)


class _Cat(nn.Module):
    """Apply ``net`` to concat(z, a) (and an optional output activation)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, a], -1))


class _HeadsLast(_Cat):
    """The ensemble on concat(z, a), heads moved next to the features ([*B, K, bins]) to fit a TensorDict."""

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return super().forward(z, a).movedim(0, -2)


class _Method(nn.Module):
    """``model.<name>(*tensors, **options)`` as a module, for a TensorDictModule (the model is not a submodule)."""

    def __init__(self, model: nn.Module, name: str):
        super().__init__()
        self.__dict__["model"] = model  # a plain reference: no parameter or state_dict entry twice, no cycle
        self.name = name

    def forward(self, *tensors, **options):
        return getattr(self.model, self.name)(*tensors, **options)

    def extra_repr(self) -> str:
        return f"WorldModel.{self.name}"


class WorldModel(nn.Module):
    """TD-MPC2's model. ``WorldModel(ModelConfig(...), action_low, action_high, device)``."""

    def __init__(self, config: ModelConfig | None = None, action_low=0.0, action_high=1.0, device=None, **options):
        super().__init__()
        cfg = config if config is not None else ModelConfig.from_kwargs(**options)
        self.config = cfg
        z, a, m, act = cfg.latent_dim, cfg.action_dim, cfg.mlp_dim, cfg.activation
        self.twohot = TwoHot(cfg.num_bins, cfg.vmin, cfg.vmax)
        bins = self.twohot.out_dim
        enc = mlp(cfg.obs_dim, [cfg.enc_dim] * (cfg.num_enc_layers - 1), z, act, out_act=SimNorm(cfg.simnorm_dim))
        dyn = _Cat(mlp(z + a, [m, m], z, act, out_act=SimNorm(cfg.simnorm_dim)))
        rew = _Cat(mlp(z + a, [m, m], bins, act))
        pi = PolicyPrior(z, [m, m], a, act, cfg.log_std_min, cfg.log_std_max)
        for net in (enc, dyn, rew, pi):
            init_weights(net)
        zero_last_layer(rew.net)
        self.encoder = TensorDictModule(enc, in_keys=[OBSERVATION], out_keys=[LATENT])
        self.dynamics = TensorDictModule(dyn, in_keys=[LATENT, ACTION], out_keys=[NEXT_LATENT])
        self.reward = TensorDictModule(rew, in_keys=[LATENT, ACTION], out_keys=[REWARD_LOGITS])
        self.policy = TensorDictModule(pi, in_keys=[LATENT], out_keys=[POLICY_KEYS[k] for k in PolicyPrior.OUTPUTS])
        qs = QEnsemble(z + a, [m, m], bins, cfg.num_q, act, cfg.dropout)
        self.qs = TensorDictModule(_HeadsLast(qs), in_keys=[LATENT, ACTION], out_keys=[Q_LOGITS])
        self.target_qs = qs.make_target()
        self.q_value = TensorDictModule(_Method(self, "q"), in_keys=[LATENT, ACTION], out_keys=[Q_VALUE])
        self.action_to_env = TensorDictModule(_Method(self, "to_env"), in_keys=[ACTION], out_keys=[ENV_ACTION])
        self.action_to_agent = TensorDictModule(_Method(self, "to_agent"), in_keys=[ENV_ACTION], out_keys=[ACTION])
        low = torch.as_tensor(action_low, dtype=torch.float32).expand(a).clone()
        high = torch.as_tensor(action_high, dtype=torch.float32).expand(a).clone()
        if bool((high <= low).any()):
            raise ValueError(f"action_high must exceed action_low, got {low.tolist()} / {high.tolist()}")
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        if device is not None:
            self.to(device)

    # ------------------------------------------------------------------ tensor methods (the planner's inner loop)
    @property
    def q_ensemble(self) -> QEnsemble:
        return self.qs.module.net

    @property
    def agent_low(self) -> float:
        return -1.0 if self.config.action_space == "symmetric" else 0.0

    def to_agent(self, a_env: torch.Tensor) -> torch.Tensor:
        if self.config.action_space == "unit":
            return a_env
        return 2 * (a_env - self.action_low) / (self.action_high - self.action_low) - 1

    def to_env(self, a: torch.Tensor) -> torch.Tensor:
        if self.config.action_space == "symmetric":
            a = self.action_low + (a + 1) * 0.5 * (self.action_high - self.action_low)
        return torch.minimum(torch.maximum(a, self.action_low), self.action_high)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder.module(obs)

    def next(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.dynamics.module(z, a)

    def reward_logits(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.reward.module(z, a)

    def pi(self, z: torch.Tensor, generator: torch.Generator | None = None, deterministic: bool = False,
           noise: torch.Tensor | None = None):
        """(action [*B, A], {mean, log_std, log_prob, entropy, scaled_entropy}) of the policy prior; ``noise``: the
        ε [*B, A] to use instead of drawing it from ``generator``."""
        action, *stats = self.policy.module(z, generator=generator, deterministic=deterministic, noise=noise)
        return action, dict(zip(PolicyPrior.OUTPUTS[1:], stats))

    def q_logits(self, z: torch.Tensor, a: torch.Tensor, target: bool = False, detach: bool = False,
                 heads: torch.Tensor | None = None) -> torch.Tensor:
        """Logits [K, *B, bins] of all heads (or of ``heads`` only): online, detached-online or target."""
        x = torch.cat([z, a], -1)
        return (self.target_qs if target else self.q_ensemble)(x, detach=detach, heads=heads)

    def q(self, z: torch.Tensor, a: torch.Tensor, reduce: str = "min", target: bool = False, detach: bool = False,
          generator: torch.Generator | None = None) -> torch.Tensor:
        """Decoded Q [*B, 1] reduced over two distinct random heads (``min`` or ``avg``), or all heads [K, *B, 1].

        For ``min``/``avg`` only the two chosen heads are evaluated.
        """
        if reduce == "all":
            return self.twohot.decode(self.q_logits(z, a, target=target, detach=detach))
        if reduce not in ("min", "avg"):
            raise ValueError(f"reduce must be 'min', 'avg' or 'all', got {reduce!r}")
        idx = draws.permutation(self.config.num_q, generator, z.device)[:2]
        pair = self.twohot.decode(self.q_logits(z, a, target=target, detach=detach, heads=idx))
        return pair.min(0).values if reduce == "min" else pair.mean(0)

    @torch.no_grad()
    def soft_update_target(self, tau: float) -> None:
        self.target_qs.soft_update_(self.q_ensemble, tau)

    def train(self, mode: bool = True):
        super().train(mode)
        self.target_qs.eval()
        return self

    def model_parameters(self) -> dict[str, list[nn.Parameter]]:
        """Parameter groups for the optimisers: encoder, the rest of the model, and the policy prior."""
        return {"encoder": list(self.encoder.parameters()),
                "model": [*self.dynamics.parameters(), *self.reward.parameters(), *self.qs.parameters()],
                "policy": list(self.policy.parameters())}

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in asdict(self.config).items())
