"""torch.compile at a preset: compile time (cold, then warm from the on-disk cache) and update / plan time,
eager vs compiled.

    python benchmarks/compile_speed.py --mode whole             # agent.compile: the loss compiled whole
    python benchmarks/compile_speed.py --mode networks          # each network compiled alone
    python benchmarks/compile_speed.py --presets cpu --repeats 5

Two granularities:

* ``--mode whole`` (what ``agent.compile=true`` ships): :class:`losses.CompiledTDMPC2Loss`, the loss's maths as
  one graph. Times ``TDMPC2Agent.update`` with ``agent.compile`` false and true, and the compiled loss's two
  parts run eagerly (what the TensorDict plumbing alone costs), and projects the CPU saved over ``--updates``.
* ``--mode networks``: every network of the world model compiled in place (``nn.Module.compile``: the encoder,
  dynamics, reward and policy MLPs, the online and target Q ensembles), the loss and planner left eager; times
  the update, a collection plan of 8 envs and an evaluation plan of ``eval.num_envs`` envs, and projects a run
  of ``--updates`` updates and ``--plans`` plans (the CPU preset: ≈ 5,500 and 1,250).

For each preset the script runs two child processes on one fresh inductor cache directory
(``TORCHINDUCTOR_CACHE_DIR`` under a temporary folder, ``TORCHINDUCTOR_COMPILE_THREADS=1`` so that the
compile's CPU is the child's and its gcc children's): **cold** (empty cache) and **warm** (the cache the cold
child wrote, as a second run on the machine finds it). Compile time = the CPU of the compiled agent's first
calls minus as many steady-state calls. Steady-state times come from the warm child: process CPU seconds, the
sides alternating, best of ``--repeats``. The last column compares the compiled agent's first update with the
eager agent's (same seed and batch).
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

from benchmarks.precision_speed import cpu_line


def cpu_s() -> float:
    """This process's CPU seconds and its finished children's (inductor runs gcc as a child process)."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def compile_networks(wm, dynamic: bool | None = None) -> None:
    """Compile the world model's networks in place (``nn.Module.compile``; ``dynamic``: torch.compile's)."""
    for net in (wm.encoder.module, wm.dynamics.module.net, wm.reward.module.net, wm.policy.module.net,
                wm.q_ensemble, wm.target_qs):
        net.compile(dynamic=dynamic)


def whole_update(preset: str, repeats: int) -> dict:
    """The update three ways, same seed and batch: ``agent.compile=false``, the compiled loss's two parts run
    eagerly, and ``agent.compile=true`` (:class:`losses.CompiledTDMPC2Loss`)."""
    from benchmarks.batched_seeds import as_td, build_agents, make_batch
    from losses import CompiledTDMPC2Loss
    torch.set_num_threads(1)
    (eager,), _, b = build_agents(preset, 1)
    (parts,), _, _ = build_agents(preset, 1)
    parts._loss = CompiledTDMPC2Loss(parts.loss, compile=False)
    (comp,), _, _ = build_agents(preset, 1, ["agent.compile=true"])
    x = make_batch(b, eager.slice_len, 0)
    ref, _ = eager.update(as_td(x))
    t0 = cpu_s()
    got, _ = comp.update(as_td(x))
    comp.update(as_td(x))
    first = cpu_s() - t0
    sides = {"agent": lambda: eager.update(as_td(x)), "parts eager": lambda: parts.update(as_td(x)),
             "compiled": lambda: comp.update(as_td(x))}
    best = {k: float("inf") for k in sides}
    for _ in range(repeats):
        for k, fn in sides.items():
            t = time.process_time()
            fn()
            fn()
            best[k] = min(best[k], (time.process_time() - t) / 2 * 1e3)
    diff = max(abs(got[k] - ref[k]) / max(1e-6, abs(ref[k])) for k in ref)
    return {**best, "compile_s": first - 2 * best["compiled"] / 1e3, "batch": b, "rel_diff": diff}


def networks(preset: str, repeats: int, dynamic: bool | None = None) -> dict:
    """Update, collection plan and evaluation plan, eager vs every network compiled, same seed and inputs."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from benchmarks.batched_seeds import as_td, make_batch
    from training.setup import make_agent, make_env, make_intrinsic
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=[f"preset={preset}"]),
                                     resolve=True, enum_to_str=True)
    intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
    env = make_env(cfg["env"], 8, "cpu", intrinsic)
    eager, comp = make_agent(cfg, env, "cpu", intrinsic), make_agent(cfg, env, "cpu", intrinsic)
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
                    help="networks: each network compiled in place; whole: agent.compile (the loss compiled whole)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--updates", type=int, default=5500, help="updates of the projected run")
    ap.add_argument("--plans", type=int, default=1250, help="plans of 8 envs of the projected run")
    ap.add_argument("--dynamic", choices=["auto", "false"], default="auto",
                    help="torch.compile's dynamic (networks mode): auto (None: dynamic after a shape change) or "
                         "false (one graph per shape)")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        res = (networks(args.child, args.repeats, None if args.dynamic == "auto" else False) if args.mode == "networks"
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
            saved = args.updates * (r["agent"] - r["compiled"]) / 1e3
            diff = max(res["cold"]["rel_diff"], r["rel_diff"])
            rows.append(f"| {preset} (batch {r['batch']}) | {cold:.0f} s | {warm:.0f} s | {r['agent']:.1f} ms | "
                        f"{r['parts eager']:.1f} ms | {r['compiled']:.1f} ms | "
                        f"{r['agent'] / r['compiled']:.2f}× | {saved:.0f} s | {diff:.1e} |")
        print(rows[-1], flush=True)
    print(f"\n{cpu_line()}; gcc for inductor's C++; 1 thread; process CPU time, best of {args.repeats} alternating "
          f"repeats; 1-min load average {load0:.2f} → {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    if args.mode == "networks":
        print(f"| preset | compile, cold cache | compile, warm cache | update eager / compiled | plan (8 envs) "
              f"eager / compiled | eval plan eager / compiled | run ({args.updates} updates + {args.plans} plans) "
              f"eager | compiled + warm compile | first update, largest relative metric difference |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    else:
        print(f"| preset | compile, cold cache | compile, warm cache | update, agent.compile=false | its two parts "
              f"eager | agent.compile=true | gain | CPU saved over {args.updates} updates | first update's metrics vs "
              f"eager, largest relative difference |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
