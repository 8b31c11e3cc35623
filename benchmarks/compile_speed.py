"""torch.compile of TD-MPC2's networks at a preset: compile time (cold, then warm from the on-disk cache) and
update / plan time, eager vs compiled.

    python benchmarks/compile_speed.py                          # presets cpu and regime
    python benchmarks/compile_speed.py --presets cpu --repeats 5

What is compiled: every network of the world model in place (``nn.Module.compile``, so the state dict keys do
not change): the encoder, dynamics and reward MLPs, the policy prior's MLP and the online and target Q
ensembles (``torch.compile`` defaults: inductor, C++ codegen with the system gcc). The TensorDict plumbing, the
loss's reductions, the optimiser and the planner's MPPI loop stay eager.

For each preset the script runs two child processes on one fresh inductor cache directory
(``TORCHINDUCTOR_CACHE_DIR`` under a temporary folder, ``TORCHINDUCTOR_COMPILE_THREADS=1`` so that the
compile's CPU is this process's and its gcc children's): **cold** (empty cache) and **warm** (the cache the cold child wrote, as a
second run of a study would find it). Each child builds an eager and a compiled agent with the same seed,
times the compiled agent's first calls (an update at the preset's batch, a collection plan of 8 envs, an
evaluation plan of ``eval.num_envs`` envs: every shape a run meets; this CPU time minus the steady-state
calls' is the compile time), then alternates eager and compiled updates and plans (process CPU seconds, best of
``--repeats``) and checks that the two agents' first updates agree. The table projects a CPU-preset run
(``--updates``, ``--plans``: ≈ 5,500 updates and 1,250 plans of 8 envs) with and without compiling.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.precision_speed import cpu_line  # noqa: E402


def compile_networks(wm, dynamic: bool | None = None) -> None:
    """Compile the world model's networks in place (``nn.Module.compile``; ``dynamic``: torch.compile's)."""
    for net in (wm.encoder.module, wm.dynamics.module.net, wm.reward.module.net, wm.policy.module.net,
                wm.q_ensemble, wm.target_qs):
        net.compile(dynamic=dynamic)


def tensor_loss(wm, scale, x: dict, draws: dict, discount: float, rho: float, tau: float):
    """``TDMPC2Loss`` (TD target, no PER weights, official policy loss, ``avg`` policy Q) written on the world
    model's tensor methods with the random draws passed in: a function torch.compile can take whole (the loss
    itself goes through TensorDicts and generators, where dynamo breaks the graph ~20 times).
    → (total loss, the new running Q scale)."""
    obs, next_obs, reward = x["observation"], x["next_observation"], x["reward"]
    b, h = obs.shape[:2]
    w = rho ** torch.arange(h + 1, dtype=torch.float32)
    action = wm.to_agent(x["action"])
    with torch.no_grad():
        next_z = wm.encode(next_obs)
    z = wm.encode(obs[:, 0])
    zs, consistency = [z], 0.0
    for t in range(h):
        z = wm.next(z, action[:, t])
        consistency = consistency + w[t] * (z - next_z[:, t]).pow(2).mean(-1)
        zs.append(z)
    zs = torch.stack(zs, 1)
    with torch.no_grad():
        a_next, _ = wm.pi(next_z, noise=draws["eps_target"])
        q_next = wm.twohot.decode(wm.q_logits(next_z, a_next, target=True, heads=draws["heads_target"])).min(0).values
        y = reward + discount * (~x["terminated"]).float() * q_next
    q_logits = wm.q_logits(zs[:, :-1], action)                                      # [K, B, H, bins]
    reward_ce = wm.twohot.loss(wm.reward_logits(zs[:, :-1], action), reward).squeeze(-1)
    value_ce = wm.twohot.loss(q_logits, y.unsqueeze(0).expand_as(q_logits[..., :1])).squeeze(-1)
    model = (20.0 * (consistency / h).mean() + 0.1 * ((reward_ce * w[:h]).sum(-1) / h).mean()
             + 0.1 * ((value_ce * w[:h]).sum(-1).mean(0) / h).mean())
    a_pi, stats = wm.pi(zs.detach(), noise=draws["eps_pi"])
    q_pi = wm.twohot.decode(wm.q_logits(zs.detach(), a_pi, detach=True, heads=draws["heads_pi"])).mean(0)
    q = torch.quantile(q_pi[:, 0].detach().flatten(), torch.tensor([0.05, 0.95]))
    new_scale = scale.lerp((q[1] - q[0]).clamp_min(1.0).reshape(1), tau)
    pi_obj = -(1e-4 * stats["scaled_entropy"] + q_pi / new_scale)
    return model + (pi_obj.squeeze(-1).mean(0) * w).mean(), new_scale


class TensorUpdate:
    """``TDMPC2Agent.update`` on :func:`tensor_loss` (optionally compiled whole), with the agent's optimisers,
    clipping and target update, drawing its randoms from the loss's generator in the loss's order."""

    def __init__(self, agent, compiled: bool):
        self.a = agent
        loss = agent.loss
        fn = lambda wm, scale, x, d: tensor_loss(wm, scale, x, d, loss.discount, loss.rho, loss.scale.tau)  # noqa
        self.fn = torch.compile(fn) if compiled else fn

    def __call__(self, x: dict) -> float:
        a, g = self.a, self.a.loss.generator
        wm = a.world_model
        b, h = x["observation"].shape[:2]
        draws = {"eps_target": torch.randn(b, h, 3, generator=g),
                 "heads_target": torch.randperm(wm.config.num_q, generator=g)[:2],
                 "eps_pi": torch.randn(b, h + 1, 3, generator=g),
                 "heads_pi": torch.randperm(wm.config.num_q, generator=g)[:2]}
        wm.train()
        total, scale = self.fn(wm, a.loss.scale.value, x, draws)
        a.optim.zero_grad(set_to_none=True)
        a.pi_optim.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(a._model_params, a.grad_clip)
        torch.nn.utils.clip_grad_norm_(a._pi_params, a.grad_clip)
        a.optim.step()
        a.pi_optim.step()
        wm.soft_update_target(a.tau)
        a.loss.scale.value.copy_(scale.detach())
        return float(total.detach())


def whole_update(preset: str, repeats: int) -> dict:
    """The update three ways (agent, tensor-level eager, tensor-level compiled), same seed and batch."""
    from benchmarks.batched_seeds import as_td, build_agents, make_batch
    torch.set_num_threads(1)
    agents = [build_agents(preset, 1)[0][0] for _ in range(3)]
    b = build_agents(preset, 1)[2]
    x = make_batch(b, agents[0].slice_len, 0)
    ref, _ = agents[0].update(as_td(x))
    eager, comp = TensorUpdate(agents[1], False), TensorUpdate(agents[2], True)
    t0 = cpu_s()
    got = comp(x)
    comp(x)
    first = cpu_s() - t0
    check = eager(x)
    total_ref = ref["loss_model"] + ref["loss_pi"]
    sides = {"agent": lambda: agents[0].update(as_td(x)), "tensor eager": lambda: eager(x),
             "tensor compiled": lambda: comp(x)}
    best = {k: float("inf") for k in sides}
    for _ in range(repeats):
        for k, fn in sides.items():
            t = time.process_time()
            fn()
            fn()
            best[k] = min(best[k], (time.process_time() - t) / 2 * 1e3)
    return {**best, "compile_s": first - 2 * best["tensor compiled"] / 1e3, "batch": b,
            "rel_diff_compiled": abs(got - total_ref) / abs(total_ref), "rel_diff_eager": abs(check - total_ref) / abs(total_ref)}


def cpu_s() -> float:
    """This process's CPU seconds and its finished children's (inductor runs gcc as a child process)."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def child(preset: str, repeats: int, dynamic: bool | None = None) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from benchmarks.batched_seeds import as_td, make_batch
    from training.setup import make_agent, make_env
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=[f"preset={preset}"]),
                                     resolve=True, enum_to_str=True)
    env = make_env(cfg["env"], 8, "cpu", cfg["intrinsic"])
    eager, comp = make_agent(cfg, env, "cpu"), make_agent(cfg, env, "cpu")
    compile_networks(comp.world_model, dynamic)
    b, h = int(cfg["batch_size"]), eager.slice_len
    batch = as_td(make_batch(b, h, 0))
    n_eval = int(cfg["eval"]["num_envs"] or cfg["eval"]["episodes"])
    obs = {n: TensorDict({"observation": torch.rand(n, 10, generator=torch.Generator().manual_seed(n)),
                          "is_init": torch.zeros(n, 1, dtype=torch.bool)}, [n]) for n in (8, n_eval)}

    def calls(a):
        return {"update": lambda: a.update(batch.clone()),
                "plan": lambda: a.act(obs[8].clone()),
                "eval plan": lambda: a.act(obs[n_eval].clone(), explore=False)}

    ce, cc = calls(eager), calls(comp)
    m_eager, _ = eager.update(batch.clone())
    t0 = cpu_s()
    m_comp, _ = comp.update(batch.clone())       # compiles forward and backward of every network's shapes
    for k in ("plan", "eval plan"):
        cc[k]()
        cc[k]()                                  # the warm-started plan and a second shape pass
    cc["update"]()
    first = cpu_s() - t0
    best = {f"{k} {side}": float("inf") for k in ce for side in ("eager", "compiled")}
    for _ in range(repeats):
        for k in ce:
            for side, fns in (("eager", ce), ("compiled", cc)):
                t = time.process_time()
                fns[k]()
                fns[k]()
                best[f"{k} {side}"] = min(best[f"{k} {side}"], (time.process_time() - t) / 2 * 1e3)
    steady = (2 * best["update compiled"] + 2 * best["plan compiled"] + 2 * best["eval plan compiled"]) / 1e3
    diff = max(abs(m_eager[k] - m_comp[k]) / max(1e-6, abs(m_eager[k])) for k in m_eager)
    return {**best, "compile_s": first - steady, "batch": b, "eval_envs": n_eval, "first_update_rel_diff": diff}


def run_children(preset: str, args) -> dict:
    """Cold then warm child on one fresh inductor cache → {"cold": ..., "warm": ...}."""
    res = {}
    with tempfile.TemporaryDirectory(prefix="micebench-inductor-") as cache:
        env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": cache, "TORCHINDUCTOR_COMPILE_THREADS": "1",
               "PYTHONPATH": str(ROOT)}
        for run in ("cold", "warm"):
            out = subprocess.run([sys.executable, __file__, "--child", preset, "--mode", args.mode, "--repeats",
                                  str(args.repeats), "--dynamic", args.dynamic],
                                 env=env, capture_output=True, text=True, check=True)
            res[run] = json.loads(out.stdout.strip().splitlines()[-1])
    return res


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["cpu", "regime"])
    ap.add_argument("--mode", choices=["networks", "whole"], default="networks",
                    help="networks: each network compiled in place; whole: the tensor-level update compiled whole")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--updates", type=int, default=5500, help="updates of the projected run")
    ap.add_argument("--plans", type=int, default=1250, help="plans of 8 envs of the projected run")
    ap.add_argument("--dynamic", choices=["auto", "false"], default="auto",
                    help="torch.compile's dynamic (networks mode): auto (None: dynamic after a shape change) or "
                         "false (one graph per shape)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        res = (child(args.child, args.repeats, None if args.dynamic == "auto" else False) if args.mode == "networks"
               else whole_update(args.child, args.repeats))
        print(json.dumps(res))
        return
    load0 = os.getloadavg()[0]
    rows = []
    for preset in args.presets:
        res = run_children(preset, args)
        r, cold, warm = res["warm"], res["cold"]["compile_s"], res["warm"]["compile_s"]   # steady state: warm child
        if args.mode == "networks":
            eager_s = (args.updates * r["update eager"] + args.plans * r["plan eager"]) / 1e3
            comp_s = (args.updates * r["update compiled"] + args.plans * r["plan compiled"]) / 1e3
            diff = max(res["cold"]["first_update_rel_diff"], r["first_update_rel_diff"])
            rows.append(f"| {preset} (batch {r['batch']}), dynamic {args.dynamic} | {cold:.0f} s | {warm:.0f} s | "
                        f"{r['update eager']:.1f} / {r['update compiled']:.1f} ms | "
                        f"{r['plan eager']:.1f} / {r['plan compiled']:.1f} ms | "
                        f"{r['eval plan eager']:.0f} / {r['eval plan compiled']:.0f} ms ({r['eval_envs']} envs) | "
                        f"{eager_s:.0f} s | {comp_s:.0f} + {warm:.0f} s | {diff:.1e} |")
        else:
            saved = args.updates * (r["agent"] - r["tensor compiled"]) / 1e3
            diff = max(res["cold"]["rel_diff_compiled"], r["rel_diff_compiled"])
            rows.append(f"| {preset} (batch {r['batch']}) | {cold:.0f} s | {warm:.0f} s | {r['agent']:.1f} ms | "
                        f"{r['tensor eager']:.1f} ms | {r['tensor compiled']:.1f} ms | "
                        f"{r['agent'] / r['tensor compiled']:.2f}× | {saved:.0f} s | {diff:.1e} |")
        print(rows[-1], flush=True)
    print(f"\n{cpu_line()}; gcc for inductor's C++; 1 thread; process CPU time, best of {args.repeats} alternating "
          f"repeats; 1-min load average {load0:.2f} → {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    if args.mode == "networks":
        print(f"| preset | compile, cold cache | compile, warm cache | update eager / compiled | plan (8 envs) "
              f"eager / compiled | eval plan eager / compiled | run ({args.updates} updates + {args.plans} plans) "
              f"eager | compiled + warm compile | first update, largest relative metric difference |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    else:
        print(f"| preset | compile, cold cache | compile, warm cache | agent.update | tensor-level eager | "
              f"tensor-level compiled | gain over agent.update | CPU saved over {args.updates} updates | "
              f"first update's loss vs agent.update, relative |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
