"""The main job's training speed side by side with an earlier commit: env steps per second of training.

    python benchmarks/main_job_speed.py                          # this checkout vs 342306f, 2 rounds
    python benchmarks/main_job_speed.py --base 342306f --rounds 3 --steps 4000 -- agent.precision=bf16

Each round runs ``python -m training.train`` (its default config, plus the overrides after ``--``) once from a
``git worktree`` of ``--base`` and once from this checkout, alternating which goes first, in fresh run directories
under a temporary folder, so both sides see the same machine load. Only evaluation is made negligible on both
sides (``eval.every`` beyond the run, one final episode on one env): the rate is training only. It is measured
from ``train.csv`` after the random seed steps and the pretraining updates, between the first row past
``--skip`` env steps and the last row: (steps) / (training wall-clock). Prints one markdown table with the CPU load
(1-minute load average before and after each run) and the ratio of the medians.
"""
from __future__ import annotations

import argparse
import csv
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def load1() -> float:
    return os.getloadavg()[0]


def train_rate(code_dir: pathlib.Path, run_dir: pathlib.Path, steps: int, skip: int, overrides: list[str]) -> float:
    """Env steps/s of training between the first train.csv row past ``skip`` steps and the last one."""
    cmd = [sys.executable, "-m", "training.train", f"total_steps={steps}", f"eval.every={10 * steps}",
           "eval.episodes=1", "eval.num_envs=1", "checkpoint.every=1000000000", "progress=false",
           f"hydra.run.dir={run_dir}", *overrides]
    env = {**os.environ, "PYTHONPATH": str(code_dir), "RL_WARNINGS": "0"}
    subprocess.run(cmd, cwd=code_dir, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with (run_dir / "train.csv").open() as f:
        rows = [(float(r["step"]), float(r["wall_s"])) for r in csv.DictReader(f)]
    rows = [r for r in rows if r[0] > skip]
    if len(rows) < 2:
        raise RuntimeError(f"{run_dir}: fewer than two train.csv rows past {skip} steps; raise --steps")
    (s0, w0), (s1, w1) = rows[0], rows[-1]
    return (s1 - s0) / (w1 - w0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="342306f", help="the commit to compare with")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=4000, help="total env steps per run")
    ap.add_argument("--skip", type=int, default=2000, help="env steps left out (seed steps + pretraining)")
    args, overrides = ap.parse_known_args(argv)
    overrides = [o for o in overrides if o != "--"]
    rates: dict[str, list[float]] = {"base": [], "this": []}
    loads: list[float] = []
    with tempfile.TemporaryDirectory(prefix="main-job-speed-") as tmp:
        tmp = pathlib.Path(tmp)
        base_dir = tmp / "base"
        subprocess.run(["git", "worktree", "add", "--detach", str(base_dir), args.base], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            sides = {"base": base_dir, "this": ROOT}
            for r in range(args.rounds):
                order = ("base", "this") if r % 2 == 0 else ("this", "base")
                for side in order:
                    loads.append(load1())
                    t0 = time.time()
                    rate = train_rate(sides[side], tmp / f"{side}{r}", args.steps, args.skip, overrides)
                    loads.append(load1())
                    rates[side].append(rate)
                    print(f"round {r} {side}: {rate:.2f} env steps/s ({time.time() - t0:.0f} s)", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base_dir)], cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"\nmain job ({' '.join(overrides) or 'default config'}), {args.steps} env steps per run, rate past "
          f"{args.skip}; 1-min load average {min(loads):.2f}–{max(loads):.2f} on {os.cpu_count()} cores\n")
    print("| side | commit | env steps/s of training (per round) | median |")
    print("|---|---|---|---:|")
    for side, commit in (("base", args.base), ("this", head.strip())):
        print(f"| {side} | {commit} | {', '.join(f'{x:.2f}' for x in rates[side])} | {med[side]:.2f} |")
    print(f"\nratio this / base: **{med['this'] / med['base']:.2f}×**")


if __name__ == "__main__":
    main()
