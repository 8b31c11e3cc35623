"""``MPPIPlanner``: TD-MPC2's model-predictive path integral planner, batched over N environments.

TensorDict interface (batch ``[N]``): reads ``observation`` [N, obs] and, if present, ``is_init`` [N, 1] bool
(True on an episode's first step: no warm start there) and, if present, ``active`` [N, 1] bool (plan only for
these envs: evaluation marks the envs whose episode is not recorded; the others' actions are unchanged); writes
``action`` [N, A] in the **env's** action box.
Inside, an act runs the model's TensorDict modules on a TensorDict of its own (keys: :mod:`modules.world_model`):
``encoder`` (``observation`` → ``("tdmpc2", "latent")``), then the MPPI plan below or the ``policy`` prior (→
``("tdmpc2", "action")``, agent box), then ``action_to_env`` (→ ``action``); only ``action`` reaches the caller's
TensorDict. The warm-start means of the N envs live in the planner (``prev_mean`` [N, H, A]), so one planner instance drives
one batched env.

One plan (per env, all envs in one tensor program):

1. z = enc(o); roll ``num_pi_trajs`` trajectories of the policy prior through the latent dynamics;
2. Gaussian over action sequences [H, A]: mean 0 (warm start: the previous plan's mean shifted by one step),
   std ``max_std``;
3. ``iterations`` times: sample ``num_samples − num_pi_trajs`` sequences, clamp to the action box, score all
   with G = Σ_t γ^t r̂_t + γ^H Q(z_H, π(z_H)), keep the ``num_elites`` best, weight them by
   exp(temperature·(G − max G)) and refit mean and std (std clamped to [min_std, max_std]);
4. pick one elite by sampling the weights (Gumbel-max), take its first action, add N(0, std₀)·``train_noise``
   when exploring; clamp.

``mpc=False`` acts with the policy prior alone (its mean in eval mode). Every random draw uses the planner's
seeded generator, whose state is part of ``state_dict`` (``_extra_state``).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from .precision import autocast, resolve_precision
from .world_model import ACTION, ENV_ACTION, LATENT, OBSERVATION, WorldModel


class MPPIPlanner(TensorDictModuleBase):
    """Batched TD-MPC2 planner over a :class:`WorldModel`.

    Args:
        world_model: the model to plan with.
        discount: γ used inside the planning return.
        horizon: H, planning horizon in env steps.
        iterations, num_samples, num_elites, num_pi_trajs, min_std, max_std, temperature: MPPI settings
            (defaults: the official TD-MPC2's).
        plan_value: ``avg`` (official) or ``min`` (the authors' fork) of two random online Q heads at z_H.
        train_noise: scale of the N(0, std₀) exploration noise when ``exploration`` is on (official 1, fork 0).
        mpc: plan (True) or act with the policy prior only (False).
        seed: seed of the planner's generator.
    """

    def __init__(self, world_model: WorldModel, discount: float = 0.9833, horizon: int = 3, iterations: int = 6,
                 num_samples: int = 512, num_elites: int = 64, num_pi_trajs: int = 24, min_std: float = 0.05,
                 max_std: float = 2.0, temperature: float = 0.5, plan_value: str = "avg", train_noise: float = 1.0,
                 mpc: bool = True, seed: int = 0, observation_key="observation", action_key="action",
                 is_init_key="is_init", active_key="active", precision: str = "fp32"):
        super().__init__()
        if not 0 <= num_pi_trajs < num_samples:
            raise ValueError(f"need 0 <= num_pi_trajs < num_samples, got {num_pi_trajs} and {num_samples}")
        if not 1 <= num_elites <= num_samples:
            raise ValueError(f"need 1 <= num_elites <= num_samples, got {num_elites} and {num_samples}")
        if plan_value not in ("avg", "min"):
            raise ValueError(f"plan_value must be 'avg' or 'min', got {plan_value!r}")
        if horizon < 1 or iterations < 1:
            raise ValueError("horizon and iterations must be >= 1")
        self.world_model = world_model
        self.discount, self.horizon, self.iterations = float(discount), int(horizon), int(iterations)
        self.num_samples, self.num_elites, self.num_pi_trajs = int(num_samples), int(num_elites), int(num_pi_trajs)
        self.min_std, self.max_std, self.temperature = float(min_std), float(max_std), float(temperature)
        self.plan_value, self.train_noise, self.mpc = plan_value, float(train_noise), bool(mpc)
        self.exploration = True  # noise and stochastic policy-prior actions; switch off for evaluation
        self.observation_key, self.action_key, self.is_init_key = observation_key, action_key, is_init_key
        self.active_key = active_key
        self.precision, _ = resolve_precision(precision, world_model.action_low.device)
        self.in_keys = [observation_key, is_init_key]
        self.out_keys = [action_key]
        self.generator = torch.Generator(device=world_model.action_low.device).manual_seed(int(seed))
        self.register_buffer("prev_mean", torch.zeros(0, self.horizon, world_model.config.action_dim,
                                                      device=world_model.action_low.device))

    # ------------------------------------------------------------------ TensorDict interface
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.observation_key)
        is_init = tensordict.get(self.is_init_key, None)
        active = tensordict.get(self.active_key, None)
        n = obs.shape[0]
        is_init = (torch.ones(n, dtype=torch.bool, device=obs.device) if is_init is None
                   else is_init.reshape(n).to(torch.bool))
        action = self.act(obs, is_init, None if active is None else active.reshape(n).to(torch.bool))
        tensordict.set(self.action_key, action)
        return tensordict

    @torch.no_grad()
    def act(self, obs: torch.Tensor, is_init: torch.Tensor, active: torch.Tensor | None = None) -> torch.Tensor:
        """Observations [N, obs] and episode-start flags [N] → env actions [N, A].

        ``active`` [N] bool (optional): plan only for these envs; the others get the action box's centre. Every
        random draw is still made for all N envs, so the active envs' actions equal those of a plan over all N
        (evaluation uses this to stop planning for envs whose episode has ended)."""
        wm, n = self.world_model, obs.shape[0]
        rows = None if active is None or bool(active.all()) else torch.nonzero(active.to(obs.device)).squeeze(-1)
        td = TensorDict({OBSERVATION: obs if rows is None else obs[rows]},
                        batch_size=[n if rows is None else rows.numel()])
        was_training = wm.training
        wm.eval()  # no dropout while acting
        try:
            with autocast(obs.device, self.precision):
                wm.encoder(td)
                if not self.mpc:
                    eps = (self._normal(n, (wm.config.action_dim,), rows)
                           if rows is not None and self.exploration else None)
                    wm.policy(td, generator=self.generator, deterministic=not self.exploration, noise=eps)
                else:
                    td.set(ACTION, self._plan(td.get(LATENT), is_init if rows is None else is_init[rows], n, rows))
                wm.action_to_env(td)
        finally:
            wm.train(was_training)
        if rows is None:
            return td.get(ENV_ACTION)
        out = ((wm.action_low + wm.action_high) / 2).expand(n, -1).clone()
        out[rows] = td.get(ENV_ACTION)
        return out

    # ------------------------------------------------------------------ MPPI
    def _normal(self, n: int, shape: tuple, rows: torch.Tensor | None) -> torch.Tensor:
        """N(0, 1) draws [n, *shape] from the planner's generator, restricted to ``rows`` (None: all)."""
        x = torch.randn((n, *shape), generator=self.generator, device=self.generator.device)
        return x if rows is None else x[rows]

    def _rollout_value(self, z: torch.Tensor, actions: torch.Tensor, n: int, rows) -> torch.Tensor:
        """Return G of action sequences [N, S, H, A] from latents [N, S, Z] → [N, S]."""
        wm = self.world_model
        g_ret = torch.zeros(actions.shape[:2] + (1,), device=z.device, dtype=z.dtype)
        disc = 1.0
        for t in range(self.horizon):
            r = wm.twohot.decode(wm.reward_logits(z, actions[:, :, t]))
            z = wm.next(z, actions[:, :, t])
            g_ret = g_ret + disc * r
            disc *= self.discount
        a_h, _ = wm.pi(z, noise=self._normal(n, actions.shape[1:2] + actions.shape[-1:], rows))
        q = wm.q(z, a_h, reduce=self.plan_value, generator=self.generator)
        return torch.nan_to_num(g_ret + disc * q, nan=0.0).squeeze(-1)

    def _plan(self, z: torch.Tensor, is_init: torch.Tensor, n_all: int | None = None,
              rows: torch.Tensor | None = None) -> torch.Tensor:
        """One MPPI plan for latents z [n, Z] (the ``rows`` of ``n_all`` envs; None: all) → agent-box actions."""
        wm, g, h = self.world_model, self.generator, self.horizon
        n, adim = z.shape[0], wm.config.action_dim
        n_all = n if n_all is None else n_all
        lo, hi = wm.agent_low, 1.0
        s, p, e = self.num_samples, self.num_pi_trajs, self.num_elites
        # policy-prior proposals [N, P, H, A]
        pi_actions = z.new_empty(n, p, h, adim)
        if p:
            zp = z.unsqueeze(1).expand(n, p, -1)
            for t in range(h):
                pi_actions[:, :, t], _ = wm.pi(zp, noise=self._normal(n_all, (p, adim), rows))
                if t < h - 1:
                    zp = wm.next(zp, pi_actions[:, :, t])
        # Gaussian, warm-started from the previous plan except on an episode's first step
        mean = z.new_zeros(n, h, adim)
        if self.prev_mean.shape[0] == n_all:
            prev = self.prev_mean if rows is None else self.prev_mean[rows]
            warm = ~is_init.to(z.device)
            mean[warm, :-1] = prev[warm, 1:]
        std = z.new_full((n, h, adim), self.max_std)
        zs = z.unsqueeze(1).expand(n, s, -1)
        actions = z.new_empty(n, s, h, adim)
        actions[:, :p] = pi_actions
        for _ in range(self.iterations):
            noise = self._normal(n_all, (s - p, h, adim), rows)
            actions[:, p:] = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(lo, hi)
            value = self._rollout_value(zs, actions, n_all, rows)                    # [N, S]
            elite_value, elite_idx = value.topk(e, dim=1)                            # [N, E]
            elite_actions = actions.gather(1, elite_idx[:, :, None, None].expand(n, e, h, adim))
            score = torch.exp(self.temperature * (elite_value - elite_value.max(1, keepdim=True).values))
            score = score / score.sum(1, keepdim=True)
            w = score[:, :, None, None]
            mean = (w * elite_actions).sum(1)
            std = ((w * (elite_actions - mean.unsqueeze(1)) ** 2).sum(1)).sqrt().clamp(self.min_std, self.max_std)
        # choose one elite sequence with probability = its weight (Gumbel-max), take its first action
        u = torch.rand((n_all, e), generator=g, device=g.device)
        u = u if rows is None else u[rows]
        gumbel = -torch.log(-torch.log(u.clamp_min(1e-20)))
        choice = (score.log() + gumbel).argmax(1)
        a = elite_actions[torch.arange(n, device=z.device), choice, 0]
        if self.exploration and self.train_noise > 0:
            a = a + self.train_noise * std[:, 0] * self._normal(n_all, (adim,), rows)
        if rows is None or self.prev_mean.shape[0] != n_all:
            self.prev_mean = mean if rows is None else mean.new_zeros(n_all, h, adim).index_copy_(0, rows, mean)
        else:
            self.prev_mean[rows] = mean
        return a.clamp(lo, hi)

    def reset(self) -> None:
        """Forget the warm starts (e.g. before an evaluation on a different batch of envs)."""
        self.prev_mean = self.prev_mean.new_zeros(0, *self.prev_mean.shape[1:])

    def get_extra_state(self):
        return {"generator": self.generator.get_state()}

    def set_extra_state(self, state) -> None:
        if state and "generator" in state:
            self.generator.set_state(state["generator"])

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        key = prefix + "prev_mean"
        if key in state_dict:  # the buffer's batch size changes with the env count
            self.prev_mean = state_dict[key].clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
