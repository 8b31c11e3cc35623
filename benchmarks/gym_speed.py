"""Single-env speed: the gymnasium view's fast path against its TorchRL path and ``BotEvadeEnv(num_envs=1)``.

    python benchmarks/gym_speed.py                              # 5 rounds x 2 s per side, this checkout
    python benchmarks/gym_speed.py --baseline /tmp/base_src     # also an older checkout (e.g. `git archive`)

Sides (each timed in a fresh subprocess, one thread, default options, uniform random (x, y, wait) actions, resets
included; the sides alternate within every round, so they share the machine's load):

* ``gym fast``: ``gymnasium.make("cellworld/BotEvade-v0")``: ``step`` calls the C kernel directly;
* ``gym via TorchRL``: the same with ``fast=False``: ``step`` goes through ``BotEvadeEnv.step``;
* ``TorchRL N=1``: ``BotEvadeEnv(num_envs=1).step_and_maybe_reset``;
* with ``--baseline DIR``: ``gymnasium.make`` and ``step_and_maybe_reset`` of the checkout in DIR (``PYTHONPATH``).

Prints the median and range of env steps/s per side over the rounds and the CPU load (``/proc/loadavg``,
``/proc/pressure/cpu``) before and after, as a markdown table. The original cellworld_gym BotEvade env runs
about 25 env steps/s on this machine kind (docs/BENCHMARKS.md §Arena speed); it is not timed here.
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

ORIGINAL_STEPS_PER_S = 25
ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load() -> str:
    try:
        avg = open("/proc/loadavg").read().split()[:3]
    except OSError:
        avg = ["n/a"]
    try:
        pressure = open("/proc/pressure/cpu").read().split("\n")[0]
    except OSError:
        pressure = "n/a"
    return f"loadavg {' '.join(avg)}; cpu pressure {pressure}"


def measure(kind: str, seconds: float, fast: bool | None) -> dict:
    """Env steps/s of one side: ``kind`` "gym" (``fast``: None leaves the option out, for older checkouts) or
    "torchrl" (``step_and_maybe_reset`` of one env)."""
    import numpy as np
    import torch
    torch.set_num_threads(1)
    import cellworld  # noqa: F401  (registers the gymnasium id)
    steps = 0
    if kind == "gym":
        import gymnasium
        env = gymnasium.make("cellworld/BotEvade-v0", **({} if fast is None else {"fast": fast}))
        actions = np.random.default_rng(0).random((4096, 3), dtype=np.float32)
        env.reset(seed=0)
        for a in actions[:200]:  # warm-up
            if any(env.step(a)[2:4]):
                env.reset()
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    env.reset()
            steps += len(actions)
        path = "fast" if getattr(env.unwrapped, "fast", False) else "torchrl"
    else:
        from cellworld.env import BotEvadeEnv
        env = BotEvadeEnv(num_envs=1)
        env.set_seed(0)
        g = torch.Generator().manual_seed(0)
        td = env.reset()
        for _ in range(200):
            td["action"] = torch.rand(1, 3, generator=g)
            _, td = env.step_and_maybe_reset(td)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for _ in range(512):
                td["action"] = torch.rand(1, 3, generator=g)
                _, td = env.step_and_maybe_reset(td)
            steps += 512
        path = "torchrl"
    dt = time.perf_counter() - t0
    return {"steps_per_s": steps / dt, "path": path, "cellworld": cellworld.__file__}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=2.0, help="timed seconds per side and round (after warm-up)")
    ap.add_argument("--baseline", type=pathlib.Path, default=None,
                    help="another checkout of this repository to time beside this one (its root directory)")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, fast = args.child.split(",")
        print(json.dumps(measure(kind, args.seconds, None if fast == "none" else fast == "true")))
        return
    sides = [("gym fast", ROOT, "gym,true", "fast"), ("gym via TorchRL (fast=False)", ROOT, "gym,false", "torchrl"),
             ("TorchRL `step_and_maybe_reset`, N=1", ROOT, "torchrl,none", "torchrl")]
    if args.baseline is not None:
        base = args.baseline.resolve()
        if not (base / "cellworld" / "env.py").is_file():
            sys.exit(f"--baseline {base} is not a checkout of this repository (no cellworld/env.py)")
        sides += [("baseline: `gymnasium.make` default", base, "gym,none", None),
                  ("baseline: TorchRL `step_and_maybe_reset`, N=1", base, "torchrl,none", "torchrl")]
    before = _load()
    print(f"load before: {before}", file=sys.stderr)
    rates: dict[str, list[float]] = {name: [] for name, *_ in sides}
    for r in range(args.rounds):
        for name, src, child, want in sides:
            env = dict(os.environ, PYTHONPATH=str(src))
            out = subprocess.run([sys.executable, __file__, "--child", child, "--seconds", str(args.seconds)],
                                 capture_output=True, text=True, check=False, env=env, cwd=src)
            if out.returncode:
                sys.exit(f"benchmark side {name!r} failed:\n{out.stderr[-3000:]}")
            res = json.loads(out.stdout.strip().splitlines()[-1])
            if not res["cellworld"].startswith(str(src)):
                sys.exit(f"side {name!r} imported {res['cellworld']}, not the checkout in {src}")
            if want is not None and res["path"] != want:
                sys.exit(f"side {name!r} ran the {res['path']} path, expected {want}")
            rates[name].append(res["steps_per_s"])
            print(f"  round {r + 1}: {name}: {res['steps_per_s']:,.0f} env steps/s", file=sys.stderr)
    after = _load()
    print(f"load before: {before}\nload after:  {after}\n")
    print(f"{args.rounds} rounds x {args.seconds:g} s per side, sides alternating; 1 thread, default options\n")
    print(f"| path | env steps/s (median) | min – max | µs per step | × original ({ORIGINAL_STEPS_PER_S}/s) |")
    print("|---|---:|---:|---:|---:|")
    for name, values in rates.items():
        med = statistics.median(values)
        print(f"| {name} | {med:,.0f} | {min(values):,.0f} – {max(values):,.0f} | {1e6 / med:.1f} | "
              f"{med / ORIGINAL_STEPS_PER_S:,.0f}× |")


if __name__ == "__main__":
    main()
