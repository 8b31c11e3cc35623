"""Where batching a study's seeds pays: M TD-MPC2 members as one stacked computation vs M separate agents.

    python benchmarks/batched_seeds.py                       # presets cpu and regime, M = 1, 3, 10
    python benchmarks/batched_seeds.py --presets cpu --members 1 10 --repeats 5

A timing prototype, measured before anything is built (it is not the training path):

* **update** — M members' ``TDMPC2Agent.update`` as one computation: the members' parameters and buffers stacked
  (``torch.func.stack_module_state``), the agent's own ``TDMPC2Loss`` run per member under ``torch.vmap`` +
  ``functional_call`` (``randomness="different"``: each member gets its own draws), one backward of the summed
  member losses, per-member gradient-norm clipping (model and policy groups, as the agent), one fused Adam per
  group over the stacked parameters and the Polyak update of the stacked target Q heads; vs M separate
  ``agent.update`` calls, each on its own member's batch.
* **plan** — M members × 8 envs: the planner's MPPI (``MPPIPlanner._plan`` after the encoder, warm-started) under
  ``vmap`` over the stacked world models, vs M separate ``agent.act`` calls on 8 envs.
* **step** — the training loop's work per 8 env steps at the preset's ratio of updates per plan (``--ratio``;
  the CPU preset: ≈ 5,500 updates per 1,250 plans = 4.4; the regime preset: 51,000 / 12,500 = 4.08), projected
  to env steps per CPU-second summed over the M members: separate = 8·M / (M·plan₁ + r·M·update₁), batched =
  8·M / (plan_M + r·update_M). Env stepping, replay and logging (≈ 1 % of a run) and evaluation are left out.

Timing: process CPU seconds (``time.process_time``), 1 torch thread; the two sides alternate within each repeat,
best of ``--repeats``. The first line names the CPU, its flags and the load.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.precision_speed import cpu_line

RATIO = {"cpu": 5500 / 1250, "regime": 51000 / 12500}   # updates per plan of 8 envs over a run of the preset


def build_agents(preset: str, members: int, overrides: tuple = ()):
    """M agents of ``preset`` (seeds 0..M-1, more config ``overrides``) on one 8-env BotEvade, and the preset's
    batch size."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from training.setup import make_agent, make_env, make_intrinsic
    agents = []
    for seed in range(members):
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name="train", overrides=[f"preset={preset}", f"seed={seed}", *overrides])
        cfg = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
        intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
        env = make_env(cfg["env"], 8, "cpu", intrinsic)
        agents.append(make_agent(cfg, env, "cpu", intrinsic))
    return agents, env, int(cfg["batch_size"])


def make_batch(b: int, h: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"observation": torch.rand(b, h, 10, generator=g), "action": torch.rand(b, h, 3, generator=g),
            "next_observation": torch.rand(b, h, 10, generator=g),
            "reward": (torch.rand(b, h, 1, generator=g) < 0.05).float(),
            "terminated": torch.zeros(b, h, 1, dtype=torch.bool)}


def as_td(x: dict[str, torch.Tensor]):
    from tensordict import TensorDict
    b, h = x["observation"].shape[:2]
    return TensorDict({"observation": x["observation"], "action": x["action"],
                       "next": {"observation": x["next_observation"], "reward": x["reward"],
                                "terminated": x["terminated"], "done": x["terminated"]}}, [b, h])


class _Loss(nn.Module):
    """The agent's loss as a plain module over its world model and Q scale (torchrl's ``LossModule`` overrides
    ``named_parameters`` in a way ``functional_call`` does not take)."""

    def __init__(self, loss):
        super().__init__()
        self.world_model, self.scale = loss.world_model, loss.scale
        self.__dict__["loss"] = loss

    def forward(self, td):
        return self.loss(td)


class StackedUpdate:
    """The prototype's stacked update of M agents (see the module docstring); state lives in stacked tensors."""

    def __init__(self, agents):
        mods = [_Loss(a.loss) for a in agents]
        self.loss = mods[0]                               # the module run functionally (its own state is not used)
        self.params, self.buffers = stack_module_state(mods)
        wm = {id(p): n for n, p in mods[0].named_parameters()}
        groups = agents[0].world_model.model_parameters()
        name = {k: [self.params[wm[id(p)]] for p in v] for k, v in groups.items()}
        a = agents[0]
        self.model_params, self.pi_params = name["encoder"] + name["model"], name["policy"]
        self.optim = torch.optim.Adam([{"params": name["encoder"], "lr": a.lr * a.enc_lr_scale},
                                       {"params": name["model"], "lr": a.lr}], lr=a.lr, fused=True)
        self.pi_optim = torch.optim.Adam(name["policy"], lr=a.lr, eps=1e-5, fused=True)
        self.clip, self.tau = a.grad_clip, a.tau
        tgt = [n for n in self.buffers if ".target_qs." in n] + [n for n in self.params if ".target_qs." in n]
        self.target = [(self.buffers.get(n, self.params.get(n)), self.params[n.replace("target_qs.", "qs.module.net.")])
                       for n in tgt]

        def member(params, buffers, x):
            out = functional_call(self.loss, (params, buffers), (as_td(x),))
            total = out["loss_consistency"] + out["loss_reward"] + out["loss_value"] + out["loss_pi"]
            return total, out["loss_consistency"].detach()
        self.fn = vmap(member, randomness="different")

    def _clip(self, params):
        """Per-member gradient-norm clipping: every member's group norm scaled to at most ``clip``."""
        sq = sum(p.grad.pow(2).flatten(1).sum(1) for p in params)                   # [M]
        coef = (self.clip / (sq.sqrt() + 1e-6)).clamp(max=1.0)
        for p in params:
            p.grad.mul_(coef.view(-1, *[1] * (p.dim() - 1)))

    def __call__(self, x: dict[str, torch.Tensor]) -> None:
        self.loss.world_model.train()
        total, _ = self.fn(self.params, self.buffers, x)
        self.optim.zero_grad(set_to_none=True)
        self.pi_optim.zero_grad(set_to_none=True)
        total.sum().backward()
        self._clip(self.model_params)
        self._clip(self.pi_params)
        self.optim.step()
        self.pi_optim.step()
        with torch.no_grad():
            for t, s in self.target:
                t.lerp_(s, self.tau)


class _Plan(nn.Module):
    """The planner's MPPI on encoded observations, as a module's forward (for ``functional_call``)."""

    def __init__(self, planner):
        super().__init__()
        self.planner = planner

    def forward(self, obs, is_init):
        p = self.planner
        return p._plan(p.world_model.encode(obs), is_init)


class StackedPlan:
    def __init__(self, agents, n: int):
        for a in agents:
            a.planner.prev_mean = torch.zeros(n, a.horizon, 3)   # warm-started, as mid-episode
            a.planner.exploration = True
        mods = [_Plan(a.planner) for a in agents]
        self.mod = mods[0]
        self.params, self.buffers = stack_module_state(mods)
        self.fn = vmap(lambda p, b, obs, is_init: functional_call(self.mod, (p, b), (obs, is_init)),
                       in_dims=(0, 0, 0, None), randomness="different")

    @torch.no_grad()
    def __call__(self, obs: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        self.mod.planner.world_model.eval()
        return self.fn(self.params, self.buffers, obs, is_init)


def cpu_ms(fn, calls: int) -> float:
    t = time.process_time()
    for _ in range(calls):
        fn()
    return (time.process_time() - t) / calls * 1e3


def measure(preset: str, m: int, repeats: int, calls: int) -> dict[str, float]:
    agents, env, b = build_agents(preset, m)
    h = agents[0].slice_len
    batches = [make_batch(b, h, seed) for seed in range(m)]
    stacked_batch = {k: torch.stack([x[k] for x in batches]) for k in batches[0]}
    td = env.reset().set("is_init", torch.zeros(8, 1, dtype=torch.bool))
    obs = torch.stack([td["observation"]] * m)
    is_init = torch.zeros(8, dtype=torch.bool)
    big = as_td({k: v.flatten(0, 1) for k, v in stacked_batch.items()})    # one agent, batch M·B
    one = agents[0]
    upd, plan = StackedUpdate(agents), StackedPlan(agents, 8)
    from tensordict import TensorDict
    big_obs = TensorDict({"observation": obs.flatten(0, 1), "is_init": torch.zeros(8 * m, 1, dtype=torch.bool)}, [8 * m])
    sides = {
        "update bound": lambda: one.update(big.clone()),
        "plan bound": lambda: one.act(big_obs.clone()),
        "update separate": lambda: [a.update(as_td(x)) for a, x in zip(agents, batches)],
        "update stacked": lambda: upd(stacked_batch),
        "plan separate": lambda: [a.act(td.clone()) for a in agents],
        "plan stacked": lambda: plan(obs, is_init),
    }
    for fn in sides.values():   # warm-up
        fn()
    best = {k: float("inf") for k in sides}
    for _ in range(repeats):
        for k, fn in sides.items():
            best[k] = min(best[k], cpu_ms(fn, calls))
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["cpu", "regime"])
    ap.add_argument("--members", nargs="+", type=int, default=[1, 3, 10])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--calls", type=int, default=3, help="calls per timed repeat")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    rows = []
    for preset in args.presets:
        r = RATIO[preset]
        for m in args.members:
            t = measure(preset, m, args.repeats, args.calls)
            sep = m * 8 / ((t["plan separate"] + r * t["update separate"]) / 1e3)
            bat = m * 8 / ((t["plan stacked"] + r * t["update stacked"]) / 1e3)
            bound = m * 8 / ((t["plan bound"] + r * t["update bound"]) / 1e3)
            rows.append(f"| {preset} | {m} | {t['update separate']:.0f} | {t['update stacked']:.0f} | "
                        f"{t['update separate'] / t['update stacked']:.2f}× | {t['plan separate']:.0f} | "
                        f"{t['plan stacked']:.0f} | {t['plan separate'] / t['plan stacked']:.2f}× | "
                        f"{sep:.0f} | {bat:.0f} | **{bat / sep:.2f}×** | {t['update bound']:.0f} | "
                        f"{t['plan bound']:.0f} | {bound / sep:.2f}× |")
            print(rows[-1], flush=True)
    print(f"\n{cpu_line()}; 1 thread; process CPU time, best of {args.repeats} alternating repeats of "
          f"{args.calls} calls; 1-min load average {load0:.2f} → {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    print("| preset | M | update ×M separate (ms) | update stacked (ms) | gain | plan ×M separate (ms) | "
          "plan stacked (ms) | gain | env steps/CPU-s separate | batched | step gain | bound: update M·B (ms) | "
          "bound: plan M·8 envs (ms) | bound step gain |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
