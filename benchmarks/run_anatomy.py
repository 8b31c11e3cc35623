"""Where a training run's arithmetic goes: FLOP per update, per plan and per env step, the rate each runs at
against this core's fp32 matrix-product peak, and what a checkpoint holds.

    python benchmarks/run_anatomy.py                               # preset=regime, plain TD-MPC2
    python benchmarks/run_anatomy.py --preset regime -- experiment=vp_tdmpc2 value.grid_size=4
    python benchmarks/run_anatomy.py --checkpoint outputs/.../checkpoint.pt    # also the checkpoint's parts

FLOP are counted by ``torch.utils.flop_counter.FlopCounterMode`` (matrix products and convolutions: what dominates
here; element-wise ops are not counted) over one ``agent.update`` on a [batch × horizon] window batch (forward and
backward) and one plan (``agent.act``) for the training env's ``num_envs``. Per env step a run makes
``utd_ratio`` updates and 1 / ``num_envs`` of a plan. Rates are counted FLOP per process CPU second (1 thread,
the training path's kernels: MKL's AVX-512 path where ``modules/mkl_path.py`` applies), beside the rate of a
2048³ fp32 ``torch.mm`` in the same process. The checkpoint's parts are the sizes of its top-level entries
serialised alone (the replay buffer, the agent's model and optimiser, ...).
"""
from __future__ import annotations

import argparse
import io
import os
import pathlib
import sys
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def counted(fn) -> tuple[float, float]:
    """(FLOP of one call, CPU seconds of one call: the best of 3 after a warm-up)."""
    from torch.utils.flop_counter import FlopCounterMode

    fn()
    with FlopCounterMode(display=False) as mode:
        fn()
    best = float("inf")
    for _ in range(3):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return float(mode.get_total_flops()), best


def checkpoint_parts(path: pathlib.Path) -> list[tuple[str, int]]:
    """(entry, bytes serialised alone) for each top-level entry of a checkpoint, agent and buffer split one deeper."""
    from training.checkpoint import load_checkpoint

    state = load_checkpoint(path, map_location="cpu")
    parts = []
    for key, value in state.items():
        items = value.items() if key == "agent" and isinstance(value, dict) else [(None, value)]
        for sub, v in items:
            buf = io.BytesIO()
            torch.save(v, buf)
            parts.append((key if sub is None else f"{key}.{sub}", buf.tell()))
    return parts


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="regime")
    ap.add_argument("--checkpoint", type=pathlib.Path, default=None)
    args, overrides = ap.parse_known_args(argv)
    overrides = [o for o in overrides if o != "--"]
    from modules.mkl_path import ensure

    ensure()
    torch.set_num_threads(1)
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from benchmarks.precision_speed import cpu_line
    from benchmarks.vp_update_cost import window_batch
    from training.setup import make_agent, make_env, make_intrinsic

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=[f"preset={args.preset}", *overrides]),
                                     resolve=True, enum_to_str=True)
    n = int(cfg["num_envs"])
    intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
    env = make_env(cfg["env"], n, "cpu", intrinsic)
    agent = make_agent(cfg, env, "cpu", intrinsic)
    batch = window_batch(int(cfg["batch_size"]), agent.slice_len, env.observation_spec["observation"].shape[-1], 3)
    env.set_seed(0)
    td = env.reset()
    load0 = os.getloadavg()[0]
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    mm_flop, mm_s = counted(lambda: a @ b)
    up_flop, up_s = counted(lambda: agent.update(batch.clone()))
    plan_flop, plan_s = counted(lambda: agent.act(td.clone()))
    utd = float(cfg["utd_ratio"])
    step_flop, step_s = utd * up_flop + plan_flop / n, utd * up_s + plan_s / n
    peak = mm_flop / mm_s
    print(f"{cpu_line()}; 1 thread; preset={args.preset} {' '.join(overrides)}; batch {cfg['batch_size']} x "
          f"{agent.slice_len}, {n} envs, {utd:g} updates per env step; process CPU time, best of 3; 1-min load "
          f"average {load0:.2f} -> {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    print("| work | GFLOP | CPU ms | GFLOP/s | share of the fp32 mm rate |\n|---|---:|---:|---:|---:|")
    for name, flop, s in (("torch.mm 2048³ (the reference rate)", mm_flop, mm_s), ("one update", up_flop, up_s),
                          (f"one plan ({n} envs)", plan_flop, plan_s),
                          (f"one env step ({utd:g} updates + 1/{n} plan)", step_flop, step_s)):
        print(f"| {name} | {flop / 1e9:.3f} | {s * 1e3:.1f} | {flop / s / 1e9:.1f} | {flop / s / peak:.0%} |")
    total = int(cfg["total_steps"])
    print(f"\nupdates and plans of a {total:,}-step run: {step_flop * total / 1e12:.0f} TFLOP, "
          f"≈ {step_s * total:,.0f} CPU s at these rates (seed steps, pretraining, evaluation not included)")
    if args.checkpoint is not None:
        parts = checkpoint_parts(args.checkpoint)
        print(f"\n{args.checkpoint}: {args.checkpoint.stat().st_size / 1e6:.2f} MB on disk\n")
        print("| entry | MB serialised alone |\n|---|---:|")
        for key, size in sorted(parts, key=lambda p: -p[1]):
            print(f"| {key} | {size / 1e6:.2f} |")


if __name__ == "__main__":
    main()
