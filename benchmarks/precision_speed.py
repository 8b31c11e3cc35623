"""fp32 vs bf16 autocast (``agent.precision``) side by side: matrix products of the model's shapes, TD-MPC2 updates
and plans at the main job's settings.

    python benchmarks/precision_speed.py                  # 1 thread, 3 alternating repeats
    python benchmarks/precision_speed.py --repeats 5 --model paper

Prints a markdown table: GFLOP/s of the products (M × K × N as in an update of the small model: B·H rows, the
256-wide hidden layers, the 101-bin heads) in fp32 and bf16, and milliseconds per update (``TDMPC2Agent.update``
on a [128, 3] window batch) and per plan (8 envs, the main job's ``tdmpc2_lite`` planner) with
``precision=fp32|bf16``; fp32 and bf16 calls alternate so background load hits both alike; best of the repeats.
The CPU's flags decide: with bf16 matrix units (AVX-512-BF16 / AMX) bf16 products are several times faster; with
AVX2 only torch emulates bf16 and it is far slower. The line above the table names the CPU and its flags.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def cpu_line() -> str:
    """The CPU (model, family/model numbers, the flags that select torch's kernels), torch, and MKL's path."""
    from modules.hardware import cpu
    from modules.mkl_path import active

    name, flags = cpu()
    mkl = "; MKL AVX-512 path forced (modules/mkl_path.py)" if active() else ""
    return f"{name}; flags: {', '.join(flags) or 'none of avx2/avx512/amx'}; torch {torch.__version__}{mkl}"


def best_ms(fn, repeats: int, calls: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best * 1e3


def gemm_rows(repeats: int) -> list[str]:
    rows = []
    for m, k, n in ((384, 131, 256), (384, 256, 256), (1920, 256, 101), (1024, 1024, 1024)):
        a, b = torch.randn(m, k), torch.randn(k, n)
        ab, bb = a.bfloat16(), b.bfloat16()
        t32 = t16 = float("inf")
        for _ in range(repeats):  # alternate
            t32 = min(t32, best_ms(lambda: a @ b, 1, 5))
            t16 = min(t16, best_ms(lambda: ab @ bb, 1, 5))
        flop = 2 * m * k * n / 1e6  # MFLOP → GFLOP/s with ms
        rows.append(f"| matmul {m} × {k} × {n} | {flop / t32:.1f} GFLOP/s | {flop / t16:.1f} GFLOP/s | "
                    f"{t32 / t16:.2f}× |")
    return rows


def agent_rows(model: str, repeats: int) -> list[str]:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from training.setup import make_agent, make_env, make_intrinsic

    conf = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
    agents = {}
    for precision in ("fp32", "bf16"):
        with initialize_config_dir(config_dir=conf, version_base="1.3"):
            cfg = OmegaConf.to_container(compose(config_name="train", overrides=[
                f"model={model}", f"agent.precision={precision}"]), resolve=True, enum_to_str=True)
        intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
        env = make_env(cfg["env"], 8, "cpu", intrinsic)
        agents[precision] = make_agent(cfg, env, "cpu", intrinsic)
    b, h = cfg["batch_size"], agents["fp32"].slice_len
    g = torch.Generator().manual_seed(0)
    batch = TensorDict({"observation": torch.rand(b, h, 10, generator=g), "action": torch.rand(b, h, 3, generator=g),
                        "next": {"observation": torch.rand(b, h, 10, generator=g), "reward": torch.zeros(b, h, 1),
                                 "terminated": torch.zeros(b, h, 1, dtype=torch.bool),
                                 "done": torch.zeros(b, h, 1, dtype=torch.bool)}}, [b, h])
    td = env.reset().set("is_init", torch.zeros(8, 1, dtype=torch.bool))
    for a in agents.values():  # warm-up
        a.update(batch.clone())
        a.act(td.clone())
    best = {k: {"update": float("inf"), "plan": float("inf")} for k in agents}
    for _ in range(repeats):
        for precision, a in agents.items():
            best[precision]["update"] = min(best[precision]["update"], best_ms(lambda: a.update(batch.clone()), 1, 2))
            best[precision]["plan"] = min(best[precision]["plan"], best_ms(lambda: a.act(td.clone()), 1, 2))
    return [f"| {what} ({model} model, batch {b} × {h}; plan: 8 envs) | {best['fp32'][what]:.0f} ms | "
            f"{best['bf16'][what]:.0f} ms | {best['fp32'][what] / best['bf16'][what]:.2f}× |"
            for what in ("update", "plan")]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--model", default="small")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    load0 = os.getloadavg()[0]
    rows = gemm_rows(args.repeats) + agent_rows(args.model, args.repeats)
    print(f"{cpu_line()}; {args.threads} thread(s); 1-min load average {load0:.2f} → {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores\n")
    print("| operation | fp32 | bf16 autocast | bf16 speed-up |\n|---|---:|---:|---:|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
