"""Time to result: evaluation success of a training run against wall-clock and env steps.

    python -m training.train eval.episodes=50 seed=0 hydra.run.dir=outputs/ttr/seed0      # one per seed
    python benchmarks/time_to_result.py outputs/ttr/seed* --metric goal_rate --target 0.95 --consecutive 2

Reads ``eval.csv`` of one or more run directories, prints a markdown table per run (env steps, updates, training
wall-clock, wall-clock including evaluations, success = goal without a puff, goal rate, puffs, steps to the goal),
then one row per run: the first evaluation that ends ``--consecutive`` evaluations in a row with ``--metric`` at or
above ``--target``, its wall-clock and the no-puff success there (or, when not reached, how far the run got).
Optionally plots success and goal rate against both axes.
"""
from __future__ import annotations

import argparse
import csv
import pathlib


def read_eval(run_dir) -> list[dict]:
    path = pathlib.Path(run_dir) / "eval.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: pass a training run directory")
    with path.open() as f:
        rows = [{k: float(v) if v not in ("", "nan") else float("nan") for k, v in r.items()} for r in csv.DictReader(f)]
    total_eval = 0.0
    for r in rows:
        total_eval += r["eval_s"]
        r["wall_total_s"] = r["wall_s"] + total_eval
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| env steps | updates | train wall (min) | incl. evals (min) | success | goal rate | puffs/ep | steps to goal |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {int(r['step']):,} | {int(r['updates']):,} | {r['wall_s'] / 60:.1f} | "
                     f"{r['wall_total_s'] / 60:.1f} | {r['success']:.2f} | {r['goal_rate']:.2f} | {r['puffs']:.2f} | "
                     f"{r['steps_to_goal']:.1f} |")
    return "\n".join(lines)


def first_hit(rows: list[dict], metric: str, target: float, consecutive: int) -> dict | None:
    """The evaluation that completes the first run of ``consecutive`` evaluations with ``metric >= target``."""
    streak = 0
    for r in rows:
        streak = streak + 1 if r[metric] >= target else 0
        if streak >= consecutive:
            return r
    return None


def summary(runs: dict[str, list[dict]], metric: str, target: float, consecutive: int) -> str:
    lines = [f"| run | {metric} >= {target:g} in {consecutive} consecutive evaluations | env steps | "
             "train wall (min) | incl. evals (min) | success there | evaluations | best " + metric + " |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for name, rows in runs.items():
        hit = first_hit(rows, metric, target, consecutive)
        r = hit or rows[-1]   # not reached: where the run stopped
        best = max((x[metric] for x in rows), default=float("nan"))
        lines.append(f"| {name} | {'reached' if hit else 'not reached by the last evaluation'} | "
                     f"{int(r['step']):,} | {r['wall_s'] / 60:.1f} | {r['wall_total_s'] / 60:.1f} | "
                     f"{r['success']:.2f} | {len(rows)} | {best:.2f} |")
    return "\n".join(lines)


def plot(runs: dict[str, list[dict]], png, target: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for name, rows in runs.items():
        for ax, x, scale in ((axes[0], "wall_s", 60.0), (axes[1], "step", 1000.0)):
            xs = [r[x] / scale for r in rows]
            ax.plot(xs, [r["success"] for r in rows], "-o", ms=3, label=f"{name}: success (no puff)")
            ax.plot(xs, [r["goal_rate"] for r in rows], "--s", ms=3, label=f"{name}: goal rate")
    for ax, label in zip(axes, ("training wall-clock (min)", "env steps (thousands)")):
        ax.axhline(target, color="grey", lw=0.8, ls=":")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("evaluation share of episodes")
    axes[0].set_ylim(-0.02, 1.02)
    axes[1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="training run directories")
    ap.add_argument("--target", type=float, default=0.95)
    ap.add_argument("--metric", choices=("goal_rate", "success"), default="goal_rate")
    ap.add_argument("--consecutive", type=int, default=2, help="evaluations in a row at or above the target")
    ap.add_argument("--png", default=None)
    args = ap.parse_args(argv)
    if args.consecutive < 1:
        ap.error("--consecutive must be >= 1")
    runs = {}
    for d in args.runs:
        rows = read_eval(d)
        if not rows:
            raise SystemExit(f"{d}: eval.csv has no evaluation yet")
        runs[pathlib.Path(d).name] = rows
        print(f"\n### {pathlib.Path(d).name}\n\n{table(rows)}")
    print(f"\n### Time to result\n\n{summary(runs, args.metric, args.target, args.consecutive)}")
    if args.png:
        plot(runs, args.png, args.target)


if __name__ == "__main__":
    main()
