"""Single-env speed: the gymnasium view's fast path against its TorchRL path and ``BotEvadeEnv(num_envs=1)``.

    python benchmarks/gym_speed.py                              # 5 rounds x 2 s per side, this checkout
    python benchmarks/gym_speed.py --baseline /tmp/base_src     # also an older checkout (e.g. `git archive`)

Sides (each timed in a fresh subprocess, one thread, default options, uniform random (x, y, wait) actions, resets
included; the sides alternate within every round, so they share the machine's load):

* ``gym fast``: ``gymnasium.make("cellworld/BotEvade-v0")``: ``step`` calls the C kernel directly;
* ``gym via TorchRL``: the same with ``fast=False``: ``step`` goes through ``BotEvadeEnv.step``;
* ``TorchRL N=1``: ``BotEvadeEnv(num_envs=1).step_and_maybe_reset``;
* with ``--baseline DIR``: ``gymnasium.make`` and ``step_and_maybe_reset`` of the checkout in DIR (``PYTHONPATH``);
* with ``--original-python PY``: the lab's original ``cellworld_gym.BotEvadeEnv`` (world 21_05, predator on,
  continuous actions, one torch thread), run by PY, the interpreter of a separate virtual environment holding
  cellworld_gym 0.0.139 and its dependencies (never this one: both install a top-level ``cellworld``). It reads
  its world files from a ``CELLWORLD_CACHE`` tree that this script writes from ``cellworld/data`` (the lab's own
  cell coordinates, locations, occlusions, spawn cells, next hops and visibility, re-serialised), and any other
  download it tries fails at once. It is built once (about a minute) and timed in every round, in turn.

Prints the median and range of env steps/s per side over the rounds and the CPU load (``/proc/loadavg``,
``/proc/pressure/cpu``) before and after, as a markdown table, with the ratio to the original (measured, or the
25 env steps/s recorded in docs/BENCHMARKS.md §Arena speed without ``--original-python``).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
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


def write_lab_world(cache: pathlib.Path, world: str = "21_05") -> None:
    """The cellworld_data files the original BotEvade env reads for ``world`` (JSON, the lab's layout), written under
    ``cache`` from this repository's packed copy of the lab's data (``cellworld/data``)."""
    import numpy as np
    data = ROOT / "cellworld" / "data"
    worlds = json.loads((data / "worlds.json").read_text())
    tables = np.load(data / f"{world}.npz")
    coords = np.array([(cx, cy) for cx in range(-20, 21) for cy in range(-10, 11)
                       if (cx + cy) % 2 == 0 and abs(cx) + abs(cy) <= 20])  # cell-id order, as cellworld.geometry

    def xy(a, b):
        return {"x": a, "y": b}

    def write(name: str, obj) -> None:
        path = cache / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(obj))

    pattern = ((-2, 0), (-1, 1), (1, 1), (2, 0), (1, -1), (-1, -1))
    write("world_configuration/hexagonal", {"cell_shape": {"sides": 6}, "cell_coordinates": [
        xy(int(a), int(b)) for a, b in coords], "connection_pattern": [xy(*c) for c in pattern]})
    write("world_implementation/hexagonal.canonical", {
        "cell_locations": [xy(*loc) for loc in worlds["cell_locations"]],
        "space": {"center": xy(0.5, 0.5), "shape": {"sides": 6}, "transformation": {"size": 1.0, "rotation": 0.0}},
        "cell_transformation": {"size": 0.05412658773652734, "rotation": 30.0}})  # as cellworld.lab_tables
    write(f"cell_group/hexagonal.{world}.occlusions", worlds["occlusions"][world])
    write(f"cell_group/hexagonal.{world}.spawn_locations", worlds["spawn_locations"][world])
    next_hop = tables["next_hop"].astype(np.int64)
    moves = (coords[next_hop] - coords[:, None, :]).reshape(-1, 2)  # the astar paths as moves, src-major
    write(f"paths/hexagonal.{world}.astar", {"moves": [xy(int(a), int(b)) for a, b in moves],
                                              "steps": [0] * len(moves)})
    visible = np.unpackbits(tables["visibility"], axis=1)[:, :len(coords)].astype(bool)
    write(f"graph/hexagonal.{world}.cell_visibility", [np.flatnonzero(row).tolist() for row in visible])


def serve_original(seconds: float) -> None:
    """Child of ``--original-python``: build the original env once, then time ``seconds`` of steps (at least 10)
    per line read from stdin, answering one JSON line each."""
    import numpy as np
    import requests
    import torch
    torch.set_num_threads(1)

    def offline(url, *args, **kwargs):
        raise ConnectionError(f"offline benchmark: no download of {url}")

    requests.get = offline  # the lab code asks for optional files (e.g. lppo cells) and catches the failure
    import cellworld
    import cellworld_gym
    t0 = time.perf_counter()
    env = cellworld_gym.BotEvadeEnv(world_name="21_05", use_lppos=False, use_predator=True,
                                    action_type=cellworld_gym.BotEvadeEnv.ActionType.CONTINUOUS)
    build = time.perf_counter() - t0
    actions = np.random.default_rng(0).random((4096, 2), dtype=np.float32)
    env.reset(seed=0)
    i = 0
    for _ in sys.stdin:
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or steps < 10:
            _, _, terminated, truncated, _ = env.step(actions[i % len(actions)])
            i, steps = i + 1, steps + 1
            if terminated or truncated:
                env.reset()
        print(json.dumps({"steps_per_s": steps / (time.perf_counter() - t0), "path": "original",
                          "cellworld": cellworld.__file__, "build_s": build}), flush=True)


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
    ap.add_argument("--original-python", type=pathlib.Path, default=None,
                    help="python of a separate environment with the original cellworld_gym, to time beside ours")
    ap.add_argument("--child", type=str, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child == "original":
        serve_original(args.seconds)
        return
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
    original, original_name = None, "original cellworld_gym 0.0.139 (1 torch thread)"
    if args.original_python is not None:
        cache = pathlib.Path(tempfile.mkdtemp(prefix="cellworld-data-"))
        write_lab_world(cache)
        env = dict(os.environ, CELLWORLD_CACHE=str(cache), OMP_NUM_THREADS="1", PYTHONPATH="")
        original = subprocess.Popen([str(args.original_python), __file__, "--child", "original", "--seconds",
                                     str(args.seconds)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                    env=env, cwd=cache)
    before = _load()
    print(f"load before: {before}", file=sys.stderr)
    rates: dict[str, list[float]] = {name: [] for name, *_ in sides}
    if original is not None:
        rates[original_name] = []
    for r in range(args.rounds):
        if original is not None:
            original.stdin.write("run\n")
            original.stdin.flush()
            line = original.stdout.readline()
            while line and not line.startswith("{"):  # the lab code prints notes on stdout
                line = original.stdout.readline()
            if not line:
                sys.exit(f"the original env (--original-python {args.original_python}) failed; run its child alone "
                         f"to see why: CELLWORLD_CACHE={cache} {args.original_python} {__file__} --child original")
            res = json.loads(line)
            if "site-packages" not in res["cellworld"] or res["cellworld"].startswith(str(ROOT)):
                sys.exit(f"the original side imported cellworld from {res['cellworld']}, not the lab's package")
            rates[original_name].append(res["steps_per_s"])
            print(f"  round {r + 1}: original: {res['steps_per_s']:,.1f} env steps/s (built in "
                  f"{res['build_s']:.0f} s)", file=sys.stderr)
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
    if original is not None:
        original.stdin.close()
        original.wait()
        reference, ref_name = statistics.median(rates[original_name]), "measured"
    else:
        reference, ref_name = ORIGINAL_STEPS_PER_S, f"recorded {ORIGINAL_STEPS_PER_S}/s"
    print(f"load before: {before}\nload after:  {after}\n")
    print(f"{args.rounds} rounds x {args.seconds:g} s per side, sides alternating; 1 thread, default options\n")
    print(f"| path | env steps/s (median) | min – max | µs per step | × original ({ref_name}) |")
    print("|---|---:|---:|---:|---:|")
    for name, values in rates.items():
        med = statistics.median(values)
        print(f"| {name} | {med:,.{1 if med < 100 else 0}f} | {min(values):,.{1 if med < 100 else 0}f} – "
              f"{max(values):,.{1 if med < 100 else 0}f} | {1e6 / med:,.1f} | {med / reference:,.0f}× |")


if __name__ == "__main__":
    main()
