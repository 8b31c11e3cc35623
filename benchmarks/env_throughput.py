"""Env throughput of the batched BotEvade arena: env steps/s under uniform random (x, y, wait) actions.

    python benchmarks/env_throughput.py                       # N = 1, 64, 1024, 4096 at 1 and 2 threads, C and torch
    python benchmarks/env_throughput.py --backends c --sizes 1 4096 --threads 1 --seconds 2
    python benchmarks/env_throughput.py --compile          # also torch.compile'd model steps (slow first build)

Prints a markdown table (env steps/s through TorchRL's ``step_and_maybe_reset``, the same without TorchRL's
machinery — ``env._step`` alone, i.e. our action checks, simulator and output TensorDict —, ms per env step of
the whole batch, state memory per env) plus the CPU pressure during the run; the original cellworld_gym
BotEvadeEnv runs about 25 env steps/s on this machine kind (docs/BENCHMARKS.md §Arena speed;
benchmarks/gym_speed.py times it beside one env of ours). Each row runs in a fresh subprocess so the thread
setting is clean. ``--backends``: ``c`` is the fused C kernel (the default on CPU),
``torch`` the torch engine (``BotEvadeEnv(backend=...)``).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

ORIGINAL_STEPS_PER_S = 25


def _pressure() -> str:
    try:
        return open("/proc/pressure/cpu").read().split("\n")[0]
    except OSError:
        return "n/a"


def measure(n: int, threads: int, seconds: float, options: dict, backend: str = "c") -> dict:
    """Time one configuration; ``backend``: "c", "torch" or "compiled" (torch engine through torch.compile)."""
    import torch
    torch.set_num_threads(threads)
    from cellworld.env import BotEvadeEnv
    t0 = time.perf_counter()
    compile_engine = backend == "compiled"
    env = BotEvadeEnv(num_envs=n, compile_engine=compile_engine, backend="torch" if compile_engine else backend,
                      **options)
    build = time.perf_counter() - t0
    env.set_seed(0)
    g = torch.Generator().manual_seed(0)
    td = env.reset()
    dim = env.action_spec.shape[-1]
    for _ in range(3):  # warm-up
        td["action"] = torch.rand(n, dim, generator=g)
        _, td = env.step_and_maybe_reset(td)
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td["action"] = torch.rand(n, dim, generator=g)
        _, td = env.step_and_maybe_reset(td)
        steps += 1
    dt = time.perf_counter() - t0
    # env._step alone: no TorchRL step/reset machinery (finished envs simply stay finished)
    raw_steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds / 2:
        td["action"] = torch.rand(n, dim, generator=g)
        env._step(td)
        raw_steps += 1
    raw_dt = time.perf_counter() - t0
    state_bytes = sum(v.numel() * v.element_size() for v in env.engine.state.values())
    w = env.world
    table_bytes = sum(t.numel() * t.element_size() for t in (w.waypoints, w.waypoint_count, w.los_candidates,
                                                              w.snap_free, w.snap_any, w.next_hop, w.visibility))
    kernel = env.engine.kernel  # its int32 copies of the tables, also shared by all envs of a process
    kernel_bytes = sum(t.numel() * t.element_size() for t in kernel._tables.values()) if kernel is not None else 0
    return {"num_envs": n, "threads": threads, "backend": backend, "engine": env.engine.backend,
            "env_steps_per_s": n * steps / dt, "raw_steps_per_s": n * raw_steps / raw_dt,
            "ms_per_batch_step": 1e3 * dt / steps,
            "state_bytes_per_env": state_bytes / n, "table_mb": table_bytes / 2 ** 20, "build_s": build,
            "kernel_table_mb": kernel_bytes / 2 ** 20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seconds", type=float, default=4.0, help="timed seconds per row (after warm-up)")
    ap.add_argument("--options", type=json.loads, default={}, help='env options as JSON, e.g. \'{"substeps": 10}\'')
    ap.add_argument("--backends", nargs="+", default=["c", "torch"], choices=["c", "torch"],
                    help="simulator implementations to time (BotEvadeEnv(backend=...))")
    ap.add_argument("--compile", action="store_true", help="also time compile_engine=True (torch.compile)")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        n, t, backend = args.child.split(",")
        print(json.dumps(measure(int(n), int(t), args.seconds, args.options, backend)))
        return
    print(f"CPU pressure before: {_pressure()}")
    rows = []
    for backend in args.backends + (["compiled"] if args.compile else []):
        for t in args.threads:
            for n in args.sizes:
                out = subprocess.run([sys.executable, __file__, "--child", f"{n},{t},{backend}", "--seconds",
                                      str(args.seconds), "--options", json.dumps(args.options)],
                                     capture_output=True, text=True, check=False)
                if out.returncode:
                    sys.exit(f"benchmark child N={n} threads={t} backend={backend} failed:\n{out.stderr[-3000:]}")
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
                r = rows[-1]
                if r["engine"] != ("torch" if backend == "compiled" else backend):
                    sys.exit(f"asked for backend {backend!r}, the env ran {r['engine']!r}")
                print(f"  N={n:5d} threads={t} backend={backend}: {r['env_steps_per_s']:10.0f} env steps/s "
                      f"(build {r['build_s']:.1f} s)", file=sys.stderr)
    print(f"CPU pressure after:  {_pressure()}")
    print(f"options: {args.options or 'defaults (world 21_05, 11 substeps, exact visibility, predator on)'}\n")
    print("| N envs | threads | backend | env steps/s | × original (25/s) | ms per batch step | "
          "`_step` only, steps/s | state bytes/env |")
    print("|---:|---:|---|---:|---:|---:|---:|---:|")
    names = {"c": "C kernel", "torch": "torch eager", "compiled": "torch compiled"}
    for r in rows:
        print(f"| {r['num_envs']} | {r['threads']} | {names[r['backend']]} | {r['env_steps_per_s']:,.0f} | "
              f"{r['env_steps_per_s'] / ORIGINAL_STEPS_PER_S:,.0f}× | {r['ms_per_batch_step']:.2f} | "
              f"{r['raw_steps_per_s']:,.0f} | {r['state_bytes_per_env']:.0f} |")
    print(f"\nbuild time of an env in a fresh process (world load included): {rows[0]['build_s']:.2f} s; world tables "
          f"shared by all envs of a process: {rows[0]['table_mb']:.0f} MiB"
          f" (+ {max(r['kernel_table_mb'] for r in rows):.0f} MiB for the C kernel's copies)")


if __name__ == "__main__":
    main()
