"""CPU seconds of one study run, side by side with an earlier commit: the run ``study.reproduce`` launches.

    python benchmarks/run_cpu_seconds.py                                   # CPU preset, tdmpc2 seed 0, vs 44bc15c
    python benchmarks/run_cpu_seconds.py --base 44bc15c --rounds 2 -- experiment=vp_tdmpc2 value.grid_size=4
    python benchmarks/run_cpu_seconds.py --this-overrides agent.compile=true --warm-up   # an option only this side has
    python benchmarks/run_cpu_seconds.py --base HEAD --base-env MICEBENCH_MKL_AVX512=0 --preset regime --target 0.65 \
        -- experiment=tdmpc2 total_steps=10000                  # MKL's AVX-512 path (AMD) vs its default, 10k steps
    python benchmarks/run_cpu_seconds.py --together ...         # both sides at once, beside other work (equal load)

Each round runs ``python -m training.train preset=<preset> <overrides> seed=<seed>`` (what ``study.reproduce``
runs for one condition and seed, its evaluation schedule included) once from a ``git worktree`` of ``--base`` and
once from this checkout, alternating which goes first (``--together``: both at the same time, so that both
share whatever else loads the machine), each in a fresh run directory, and measures the CPU seconds
(user + system) of the run's process with ``os.wait4``. Prints the CPU model and its vector/matrix flags, the
1-minute load average around each run, per side the CPU seconds per round, and for this checkout the split into
training and evaluation that its ``summary.json`` records; then the ratio of the medians. Both sides report the
final evaluation on the same ``eval.seed`` episodes (``eval_success``, ``eval_goal_rate`` are printed as a check
that the runs are the same kind of run, not as a comparison: one seed is noise).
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

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.precision_speed import cpu_line  # the CPU model and its vector / matrix flags


def start_run(code_dir: pathlib.Path, run_dir: pathlib.Path, args: list[str], extra_env=None):
    """Start one ``training.train`` process from ``code_dir`` → (process, its command, its log file)."""
    cmd = [sys.executable, "-m", "training.train", *args, "progress=false", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONPATH": str(code_dir), "RL_WARNINGS": "0", **(extra_env or {})}
    log = run_dir.parent / f"{run_dir.name}.log"
    with open(log, "w") as out:
        return subprocess.Popen(cmd, cwd=code_dir, env=env, stdout=out, stderr=subprocess.STDOUT), cmd, log


def wait_cpu_seconds(started) -> float:
    """CPU seconds (user + system) of a process from :func:`start_run`, once it has ended (``os.wait4``)."""
    proc, cmd, log = started
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: see {log}")
    return usage.ru_utime + usage.ru_stime


def run_cpu_seconds(code_dir: pathlib.Path, run_dir: pathlib.Path, args: list[str], extra_env=None) -> float:
    """CPU seconds (user + system) of one ``training.train`` process run from ``code_dir``."""
    return wait_cpu_seconds(start_run(code_dir, run_dir, args, extra_env))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="44bc15c", help="the commit to compare with")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default=None, help="keep the run directories here (default: a temporary folder)")
    ap.add_argument("--this-overrides", nargs="+", default=[], metavar="KEY=VALUE",
                    help="overrides for this checkout's runs only (e.g. agent.compile=true, which --base lacks)")
    ap.add_argument("--warm-up", action="store_true", help="a short untimed run of this checkout first "
                    "(fills caches such as torch.compile's on-disk one, as a study's first run does for the others)")
    ap.add_argument("--base-env", nargs="+", default=[], metavar="NAME=VALUE",
                    help="environment variables of the base side's runs only (e.g. MICEBENCH_MKL_AVX512=0)")
    ap.add_argument("--target", type=float, default=0.33, help="the ratio this / base to print beside the result")
    ap.add_argument("--together", action="store_true",
                    help="run each round's two sides at the same time (one process each) instead of one after the "
                         "other: both then share whatever else loads the machine (e.g. a study training beside)")
    args, overrides = ap.parse_known_args(argv)
    base_env = dict(v.split("=", 1) for v in args.base_env)
    overrides = [o for o in overrides if o != "--"] or ["experiment=tdmpc2"]
    run_args = [f"preset={args.preset}", *overrides, f"seed={args.seed}"]
    side_args = {"base": run_args, "this": [*run_args, *args.this_overrides]}
    print(cpu_line(), flush=True)
    cpu: dict[str, list[float]] = {"base": [], "this": []}
    summaries: dict[str, list[dict]] = {"base": [], "this": []}
    loads: list[float] = []
    with tempfile.TemporaryDirectory(prefix="run-cpu-seconds-") as tmp:
        tmp = pathlib.Path(args.keep or tmp)
        tmp.mkdir(parents=True, exist_ok=True)
        base_dir = pathlib.Path(tempfile.mkdtemp(prefix="base-")) / "code"
        subprocess.run(["git", "worktree", "add", "--detach", str(base_dir), args.base], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            sides = {"base": base_dir, "this": ROOT}
            if args.warm_up:
                short = ["total_steps=1600", "seed_steps=1500", "pretrain_updates=5", "eval.every=1000000",
                         "eval.validation_episodes=1", "eval.episodes=1", "eval.num_envs=1"]
                run_cpu_seconds(ROOT, tmp / "warm-up", [*side_args["this"], *short])   # the same shapes, briefly
            for r in range(args.rounds):
                order = ("base", "this") if r % 2 == 0 else ("this", "base")
                for group in ([order] if args.together else [(side,) for side in order]):
                    loads.append(os.getloadavg()[0])
                    t0 = time.time()
                    started = {side: start_run(sides[side], tmp / f"{side}{r}", side_args[side],
                                               base_env if side == "base" else None) for side in group}
                    for side in group:
                        cpu[side].append(wait_cpu_seconds(started[side]))
                        summaries[side].append(json.loads((tmp / f"{side}{r}" / "summary.json").read_text()))
                        print(f"round {r} {side}: {cpu[side][-1]:.0f} CPU s ({time.time() - t0:.0f} s wall"
                              f"{', both sides at once' if args.together else ''})", flush=True)
                    loads.append(os.getloadavg()[0])
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_dir)], check=False, cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout
    med = {k: statistics.median(v) for k, v in cpu.items()}
    extra = f" (this side also {' '.join(args.this_overrides)})" if args.this_overrides else ""
    extra += f" (base side with {' '.join(args.base_env)})" if args.base_env else ""
    extra += "; the two sides of a round ran at the same time" if args.together else ""
    print(f"\n{' '.join(run_args)}{extra}: CPU seconds of the whole run (training and every evaluation); "
          f"{cpu_line()}; {os.cpu_count()} logical cores; 1-min load average {min(loads):.2f}–{max(loads):.2f}\n")
    print("| side | commit | CPU s per round | median | training / evaluation CPU s (summary.json) | "
          "final eval success, goal rate |")
    print("|---|---|---|---:|---|---|")
    for side, commit in (("base", args.base), ("this", head.strip())):
        split = ", ".join(f"{s['train_cpu_s']:.0f} / {s['eval_cpu_s']:.0f}" if "eval_cpu_s" in s else "not recorded"
                          for s in summaries[side])
        final = ", ".join(f"{s['eval_success']:.2f}, {s['eval_goal_rate']:.2f}" for s in summaries[side])
        print(f"| {side} | {commit} | {', '.join(f'{x:.0f}' for x in cpu[side])} | {med[side]:.0f} | {split} | "
              f"{final} |")
    shim = {side: [s["hardware"].get("mkl_avx512_shim") for s in summaries[side] if "hardware" in s] for side in cpu}
    print(f"\nMKL AVX-512 path forced (summary.json): base {shim['base']}, this {shim['this']}")
    print(f"ratio this / base: **{med['this'] / med['base']:.2f}×** (target ≤ {args.target:g})")


if __name__ == "__main__":
    main()
