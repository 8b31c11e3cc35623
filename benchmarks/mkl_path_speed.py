"""MKL's AVX-512 path against its default, side by side: fp32 matrix products, a TD-MPC2 update and a plan.

    python benchmarks/mkl_path_speed.py                    # preset=regime, 3 alternating rounds
    python benchmarks/mkl_path_speed.py --rounds 5 --preset cpu

Each round runs this script's measurement once in a process with MKL's default kernels (``MICEBENCH_MKL_AVX512=0``)
and once in a process with the AVX-512 path forced (``modules/mkl_path.py``), alternating which goes first, and
measures in process CPU seconds (``time.process_time``, 1 thread): matrix products of the model's shapes and a
large one, one ``agent.update`` on a [batch × horizon] window batch, and one plan (``agent.act``) for the preset's
envs. The table gives the median per side and the forced path's speed-up (> 1: faster). On a CPU where
the path does not apply (Intel, or AMD without AVX-512) both sides run the same kernels and the ratio is ≈ 1.
A whole run's CPU seconds, side by side: ``benchmarks/run_cpu_seconds.py --base-env MICEBENCH_MKL_AVX512=0``.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: matrix products (m, k, n): the regime model's encoder/MLP layers over a [512 × 3] batch, and a large one
SHAPES = [(1536, 512, 512), (1536, 512, 101), (512, 64, 128), (2048, 2048, 2048)]


def _cpu_ms(fn, calls: int) -> float:
    fn()                                                              # warm-up
    t = time.process_time()
    for _ in range(calls):
        fn()
    return (time.process_time() - t) / calls * 1e3


def measure(preset: str, calls: int) -> dict:
    """One side's figures, in this process (its MKL path is whatever the process was started with)."""
    from benchmarks.vp_update_cost import make, window_batch
    from modules.mkl_path import active

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    out = {"forced": active()}
    for m, k, n in SHAPES:
        a, b = torch.randn(m, k, generator=g), torch.randn(k, n, generator=g)
        reps = max(3, int(3e9 / (2 * m * k * n)))
        out[f"matmul {m} × {k} × {n} (GFLOP/s)"] = 2 * m * k * n / _cpu_ms(lambda: a @ b, reps) / 1e6
    cfg, env, agent = make(preset, None)
    batch = window_batch(int(cfg["batch_size"]), agent.slice_len, env.observation_spec["observation"].shape[-1], 3)
    out["update (ms)"] = _cpu_ms(lambda: agent.update(batch.clone()), calls)
    from training.setup import make_env, make_intrinsic

    envs = make_env(cfg["env"], int(cfg["num_envs"]), "cpu", make_intrinsic(cfg))
    envs.set_seed(0)
    td = envs.reset()
    out[f"plan, {cfg['num_envs']} envs (ms)"] = _cpu_ms(lambda: agent.act(td.clone()), calls)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="regime")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=5, help="updates and plans timed per side per round")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.inner:
        print(json.dumps(measure(args.preset, args.calls)))
        return
    from benchmarks.precision_speed import cpu_line
    from modules.mkl_path import SWITCH, build_shim

    shim = build_shim()
    if shim is None:
        sys.exit("error: no C compiler to build the shim (modules/mkl_path.py)")
    envs = {"default": {**os.environ, SWITCH: "0", "LD_PRELOAD": ""},
            "forced": {**os.environ, "LD_PRELOAD": str(shim)}}
    results: dict[str, list[dict]] = {side: [] for side in envs}
    loads = [os.getloadavg()[0]]
    for r in range(args.rounds):
        for side in (("default", "forced") if r % 2 == 0 else ("forced", "default")):
            done = subprocess.run([sys.executable, __file__, "--inner", "--preset", args.preset, "--calls",
                                   str(args.calls)], env=envs[side], capture_output=True, text=True, check=True)
            results[side].append(json.loads(done.stdout.strip().splitlines()[-1]))
            loads.append(os.getloadavg()[0])
            print(f"round {r} {side} done", file=sys.stderr, flush=True)
    assert not any(x["forced"] for x in results["default"]) and all(x["forced"] for x in results["forced"])
    print(f"{cpu_line()}; 1 thread; preset={args.preset}; {args.rounds} alternating rounds, {args.calls} updates "
          f"and plans per side per round; process CPU time; 1-min load average {min(loads):.2f}–{max(loads):.2f} "
          f"on {os.cpu_count()} cores\n")
    print("| measure | MKL default | AVX-512 path forced | speed-up |\n|---|---:|---:|---:|")
    for key in results["default"][0]:
        if key == "forced":
            continue
        d, f = (statistics.median(x[key] for x in results[side]) for side in ("default", "forced"))
        gain = f / d if "GFLOP" in key else d / f
        print(f"| {key} | {d:.1f} | {f:.1f} | {gain:.2f}× |")


if __name__ == "__main__":
    main()
