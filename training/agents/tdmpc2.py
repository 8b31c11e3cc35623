"""``TDMPC2Agent``: the world model, planner, loss and optimisers of TD-MPC2 behind one small interface.

Implements the agent contract of :mod:`training.agents.base`; the MPPI planner is the acting policy. Acting and
the loss run the world model's TensorDict modules (keys: :mod:`modules.world_model`); the env-facing ``action`` is
in the env's box, the model's ``("tdmpc2", "action")`` in the agent's.
"""
from __future__ import annotations

import contextlib

import torch
from tensordict import TensorDict, TensorDictBase

from losses import CompiledTDMPC2Loss, LatentTDTarget, TDMPC2Loss
from modules import MPPIPlanner, WorldModel, autocast
from modules.precision import resolve_precision
from modules.world_model import ENV_ACTION, LATENT, OBSERVATION

from .base import RunContext, TorchRLAgent, check_env, check_parts


def _box(spec) -> tuple[torch.Tensor, torch.Tensor]:
    """(low, high) [A] of an action spec, batched ([N, A]) or not."""
    low, high = spec.space.low, spec.space.high
    return low.reshape(-1, low.shape[-1])[0], high.reshape(-1, high.shape[-1])[0]


class TDMPC2Agent:
    """TD-MPC2 with configurable TD target (``value``) and latent-surprise intrinsic reward.

    Args:
        env: gives the observation and action specs.
        run: the :class:`~training.agents.base.RunContext` (discount, seed, device, ``model`` → the world model's
            :class:`modules.ModelConfig`, ``value`` → the TD target class with its options, ``intrinsic`` → the latent
            surprise).
        horizon, lr, enc_lr_scale, grad_clip_norm, tau, train_mpc, precision, compile: as in
            ``conf/agent/tdmpc2.yaml``.
        loss: ``TDMPC2Loss`` with its options bound (``agent.loss``); planner: ``MPPIPlanner`` likewise
            (``agent.planner``); both are called with the world model.
    """

    action_space = "continuous"
    offline = False
    latent_model = True       # takes the latent-surprise intrinsic reward
    writes_td_error = True
    check_buffer = TorchRLAgent.check_buffer

    def __init__(self, env, run: RunContext, *, horizon: int, lr: float, enc_lr_scale: float, grad_clip_norm: float,
                 tau: float, train_mpc: bool, loss, planner, precision: str = "fp32", compile: bool = False):
        check_env(self, env)
        check_parts(self, run)
        value = run.value
        if value is not None and not (isinstance(value.func, type) and issubclass(value.func, LatentTDTarget)):
            raise ValueError(f"TD-MPC2 takes a LatentTDTarget (it bootstraps in its latent space); "
                             f"{value.func.__name__} is a torchrl estimator for Q networks: use value=variance_penalized")
        spec, seed, discount = env.action_spec, int(run.seed), run.discount
        self.device = torch.device(run.device)
        self.horizon = int(horizon)
        self.lr, self.enc_lr_scale = float(lr), float(enc_lr_scale)
        self.grad_clip, self.tau = float(grad_clip_norm), float(tau)
        with torch.random.fork_rng(devices=[]):  # the initial weights depend on the seed only, not global state
            torch.manual_seed(seed)
            self.world_model = WorldModel(run.model(obs_dim=env.observation_spec["observation"].shape[-1]),
                                          *_box(spec), device=self.device)
        self.precision, self.precision_reason = resolve_precision(precision, self.device)  # auto → fp32|bf16
        self.planner: MPPIPlanner = planner(self.world_model, discount=discount, horizon=self.horizon, seed=seed + 1,
                                            precision=self.precision)
        self.train_mpc = bool(self.planner.mpc) and bool(train_mpc)
        self.loss: TDMPC2Loss = loss(self.world_model, discount=discount, surprise_coef=run.intrinsic.surprise_coef,
                                     surprise_target=run.intrinsic.surprise_target, seed=seed + 2)
        if value is not None:   # the value node's class with its options; the agent binds the model and γ
            self.loss.make_value_estimator(value(self.world_model, gamma=discount, generator=self.loss.generator))
        if compile and self.precision != "fp32":
            raise ValueError(f"agent.compile is measured and tested in fp32 only; got precision {self.precision}")
        self.compile = bool(compile)
        self._loss = CompiledTDMPC2Loss(self.loss) if self.compile else self.loss  # same outputs, one graph
        groups = self.world_model.model_parameters()
        fused = {"fused": True}  # one kernel over all parameters (CPU and CUDA): much cheaper for small models
        self.optim = torch.optim.Adam([{"params": groups["encoder"], "lr": self.lr * self.enc_lr_scale},
                                       {"params": groups["model"], "lr": self.lr}], lr=self.lr, **fused)
        self.pi_optim = torch.optim.Adam(groups["policy"], lr=self.lr, eps=1e-5, **fused)
        self._model_params = groups["encoder"] + groups["model"]
        self._pi_params = groups["policy"]

    slice_len = property(lambda self: self.horizon)

    @property
    def policy(self) -> MPPIPlanner:
        return self.planner

    def act(self, td: TensorDictBase, explore: bool = True) -> TensorDictBase:
        """Plan (or, with ``train_mpc`` off, sample the policy prior) with exploration noise."""
        self.planner.mpc, self.planner.exploration = self.train_mpc, bool(explore)
        return self.planner(td)

    @torch.no_grad()
    def policy_actions(self, td: TensorDictBase, samples: int) -> torch.Tensor:
        """``samples`` draws of the policy prior per state, [S, samples, 3] (no planning, no noise)."""
        wm = self.world_model
        obs = td.get("observation")                                                 # [S, obs]
        z = wm.encoder(TensorDict({OBSERVATION: obs}, obs.shape[:1])).get(LATENT)
        prior = TensorDict({LATENT: z.unsqueeze(1).expand(-1, int(samples), -1)}, [obs.shape[0], int(samples)])
        was_training = wm.training
        wm.eval()
        try:
            wm.policy(prior, generator=self.planner.generator)
        finally:
            wm.train(was_training)
        return wm.action_to_env(prior).get(ENV_ACTION)

    def policy_probs(self, td: TensorDictBase):
        return None

    @contextlib.contextmanager
    def eval_policy(self, mpc: bool = True, seed: int | None = None):
        """The planner without exploration (``mpc=False``: the policy prior's mean); its warm-start state, flags
        and generator are restored afterwards, so evaluation does not disturb collection. ``seed``: plan with a
        generator seeded so (an evaluation is then a function of the weights and its seeds alone)."""
        p = self.planner
        saved = (p.prev_mean, p.mpc, p.exploration, p.generator.get_state())
        p.reset()
        p.mpc, p.exploration = bool(mpc), False
        if seed is not None:
            p.generator.manual_seed(int(seed))
        try:
            yield p
        finally:
            p.prev_mean, p.mpc, p.exploration = saved[:3]
            p.generator.set_state(saved[3])

    def update(self, batch: TensorDictBase) -> tuple[dict[str, float], torch.Tensor]:
        """One gradient step on a [B, H] window batch → (scalar metrics, per-window |TD error| [B])."""
        self.world_model.train()
        with autocast(self.device, self.precision):  # bf16 matmuls when precision=bf16; backward outside
            out = self._loss(batch)
        model_loss = out["loss_consistency"] + out["loss_reward"] + out["loss_value"]
        self.optim.zero_grad(set_to_none=True)
        self.pi_optim.zero_grad(set_to_none=True)
        (model_loss + out["loss_pi"]).backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self._model_params, self.grad_clip)
        torch.nn.utils.clip_grad_norm_(self._pi_params, self.grad_clip)
        self.optim.step()
        self.pi_optim.step()
        self.world_model.soft_update_target(self.tau)
        metrics = {k: float(v.detach()) for k, v in out.items()}
        metrics["loss_model"] = float(model_loss.detach())
        metrics["grad_norm"] = float(grad_norm)
        return metrics, batch.get(self.loss.tensor_keys.priority)[:, 0, 0]

    def state_dict(self) -> dict:
        return {"world_model": self.world_model.state_dict(), "planner": self.planner.get_extra_state(),
                "prev_mean": self.planner.prev_mean, "loss_generator": self.loss.generator.get_state(),
                "scale": self.loss.scale.state_dict(), "optim": self.optim.state_dict(),
                "pi_optim": self.pi_optim.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.world_model.load_state_dict(state["world_model"])
        self.planner.set_extra_state(state["planner"])
        self.planner.prev_mean = state["prev_mean"].clone()
        self.loss.generator.set_state(state["loss_generator"])
        self.loss.scale.load_state_dict(state["scale"])
        self.optim.load_state_dict(state["optim"])
        self.pi_optim.load_state_dict(state["pi_optim"])
