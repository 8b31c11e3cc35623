"""CPU seconds of one TD-MPC2 update with the variance-penalised target, per VP action set, at a preset.

    python benchmarks/vp_update_cost.py                        # preset=regime, 1 thread, 3 rounds of 10 updates
    python benchmarks/vp_update_cost.py --preset cpu --rounds 5
    python benchmarks/vp_update_cost.py --variants plain grid4        # the presets' choice only (fast)
    python benchmarks/vp_update_cost.py --variants grid4 grid4_all --batches early late   # the dedup's gain

Builds ``experiment=vp_tdmpc2 preset=<preset>`` agents with the VP action sets of :data:`VARIANTS` (the authors'
20 x 20 grid, the CPU preset's 4 x 4 grid, 400 and 16 uniformly sampled actions) and times ``agent.update`` on
one window batch of the preset's size in process CPU seconds (``time.process_time``: other jobs on the
machine cost wall-clock, not this process's CPU time). The variants alternate round by round so load drifts hit
them alike; the table gives the mean per update over all rounds and the ratio to plain TD-MPC2's target. The line
above the table names the CPU, its flags and the load.

Batches (``--batches``): ``early``, random observations (every next latent distinct: the penalty's full cost);
``late``, windows drawn uniformly from straight-runner episodes of the training env (``env=fixed_length``: after
the goal the arena is frozen for the rest of the 300 steps, so most rows repeat one state, as late in training).
The penalty is computed once per distinct next latent (``value.dedup``, exact); ``grid4_all`` is the 4 x 4 grid
with ``value.dedup=false``, every row evaluated.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: key -> (label, overrides of the value node); "plain": the standard target, the ratio's base (always measured)
VARIANTS = {"plain": ("tdmpc2 (no penalty)", None),
            "grid20": ("grid 20 x 20 (400 actions)", ["value.actions=grid", "value.grid_size=20"]),
            "grid4": ("grid 4 x 4 (16 actions)", ["value.actions=grid", "value.grid_size=4"]),
            "grid4_all": ("grid 4 x 4, every row (no dedup)", ["value.actions=grid", "value.grid_size=4",
                                                                "value.dedup=false"]),
            "sample400": ("sample 400 actions", ["value.actions=sample", "value.grid_size=20"]),
            "sample16": ("sample 16 actions", ["value.actions=sample", "value.grid_size=4"])}


def make(preset: str, value: list[str] | None):
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from training.setup import make_agent, make_env, make_intrinsic

    overrides = [f"preset={preset}", "experiment=tdmpc2" if value is None else "experiment=vp_tdmpc2",
                 *(value or [])]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=overrides), resolve=True,
                                     enum_to_str=True)
    intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
    env = make_env(cfg["env"], 2, "cpu", intrinsic)
    return cfg, env, make_agent(cfg, env, "cpu", intrinsic)


def window_batch(b: int, h: int, obs_dim: int, act_dim: int, seed: int = 0):
    """An ``early`` batch: random observations, every row distinct."""
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    return TensorDict({"observation": torch.rand(b, h, obs_dim, generator=g),
                       "action": torch.rand(b, h, act_dim, generator=g) * 2 - 1,
                       "next": {"observation": torch.rand(b, h, obs_dim, generator=g),
                                "reward": -torch.rand(b, h, 1, generator=g),
                                "terminated": torch.zeros(b, h, 1, dtype=torch.bool),
                                "done": torch.zeros(b, h, 1, dtype=torch.bool)}}, [b, h])


def late_batch(cfg: dict, b: int, h: int, seed: int = 0):
    """A ``late`` batch: b windows of h steps drawn uniformly from a full buffer of straight-runner episodes of the
    run's training env (fixed-length: frozen after the goal; ``buffer_capacity`` rows), and the share of distinct
    next observations."""
    from cellworld.policies import straight_policy
    from training.setup import make_env, make_intrinsic

    episodes = max(1, int(cfg["buffer_capacity"]) // int(cfg["env"]["max_steps"]))
    env = make_env(cfg["env"], episodes, "cpu", make_intrinsic(cfg))
    env.set_seed(seed)
    g = torch.Generator().manual_seed(seed)
    policy = straight_policy(episodes, g)
    steps = env.rollout(int(env.config.max_steps), lambda td: td.set("action", policy(td["observation"])),
                        break_when_any_done=False)                        # [episodes, T]
    n, t = steps.shape
    ep = torch.randint(n, (b,), generator=g)
    start = torch.randint(t - h + 1, (b,), generator=g)
    batch = steps[ep[:, None], start[:, None] + torch.arange(h)]          # [b, h]
    distinct = torch.unique(batch["next", "observation"].reshape(b * h, -1), dim=0).shape[0] / (b * h)
    return batch.select("observation", "action", ("next", "observation"), ("next", "reward"),
                        ("next", "terminated"), ("next", "done")).clone(), distinct


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="regime")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=10, help="updates per variant per round")
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS),
                    help="action sets to time (plain TD-MPC2 always)")
    ap.add_argument("--batches", nargs="+", choices=["early", "late"], default=["early"])
    args = ap.parse_args(argv)
    from modules.mkl_path import ensure

    ensure()                        # the kernels a training run uses (MKL's AVX-512 path on AMD CPUs with AVX-512)
    torch.set_num_threads(1)
    agents, share = {}, {"early": 1.0}
    for key in dict.fromkeys(["plain", *args.variants]):
        cfg, env, agent = make(args.preset, VARIANTS[key][1])
        obs_dim = env.observation_spec["observation"].shape[-1]
        b = int(cfg["batch_size"])
        for kind in args.batches:
            if kind == "early":
                batch = window_batch(b, agent.slice_len, obs_dim, 3)
            else:
                batch, share["late"] = late_batch(cfg, b, agent.slice_len)
            agent.update(batch.clone())  # warm-up
            agents[key, kind] = (agent, batch)
    load0 = os.getloadavg()[0]
    cpu_s = dict.fromkeys(agents, 0.0)
    for _ in range(args.rounds):
        for name, (agent, batch) in agents.items():      # the variants alternate, round by round
            t = time.process_time()
            for _ in range(args.updates):
                agent.update(batch.clone())
            cpu_s[name] += time.process_time() - t
    n = args.rounds * args.updates
    from benchmarks.precision_speed import cpu_line

    print(f"{cpu_line()}; 1 thread; preset={args.preset}, batch {cfg['batch_size']} x {agent.slice_len}; "
          f"{n} updates per variant; 1-min load average {load0:.2f} -> {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores\n")
    print("| VP action set | batch (distinct next obs) | CPU ms per update | x plain TD-MPC2 on that batch |\n"
          "|---|---|---:|---:|")
    for (key, kind) in agents:
        ms = cpu_s[key, kind] / n * 1e3
        base = cpu_s["plain", kind] / n * 1e3
        print(f"| {VARIANTS[key][0]} | {kind} ({share[kind]:.0%}) | {ms:.1f} | {ms / base:.2f} |")


if __name__ == "__main__":
    main()
