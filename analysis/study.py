"""Study results with the **seed as the unit**: per-seed behaviour metrics, bootstrap CIs over seeds, learning
curves (IQM over seeds with CIs), contrasts with their CI and exact tests, and the HTML behaviour report.

A study (``conf/study/<name>.yaml``, run by ``python -m training.reproduce``) maps condition names to the overrides
of their runs; :func:`write_study` finds each (condition, seed) run in the sweep directory by its stored overrides
and writes ``results/<study>/``:

* ``summary.json`` — ``{"conditions": {name: {"seeds": [...], "env_steps": n, "metrics": {metric: {"mean": m,
  "ci": [lo, hi], "per_seed": [...]}}}}, "contrasts": [...], "curves": {...}}``;
* ``report.html``, ``metrics.json`` / ``.csv`` and ``figures/`` (:func:`analysis.report.write_report`, the rollouts
  of the final evaluation pooled per condition, each seed a bootstrap unit, with the real mice as reference);
* ``figures/learning_curves.png`` and ``README.md`` (command, commit, machine, wall-clock, CPU load).

Statistics: a metric's per-seed value is its mean over that seed's final-evaluation episodes (pooled quantities —
space explored, visitation overlap — are computed over the seed's episodes). Across seeds: the mean, and a 95 %
percentile bootstrap CI (10 000 resamples of the seeds). Contrast a − b: the difference of means, its CI by
resampling each condition's seeds independently, an exact two-sided permutation test and a Mann–Whitney U test
over the seed values. With 3 seeds per condition the smallest attainable two-sided p of either test is 0.1, so
the verdict on a paper contrast rests on the CI: **reproduced** (CI excludes 0 in the paper's direction),
**contradicted** (CI excludes 0 the other way) or **inconclusive**.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import os
import pathlib
import platform
import subprocess
from collections import OrderedDict

import numpy as np
import torch
import yaml
from scipy import stats

from cellworld.trajectory import Trajectories
from cellworld.world import World

from . import metrics as M
from .jsonio import write_json
from cellworld.mouse import load_mouse

RUNTIME_KEYS = ("resume", "progress", "num_threads")

#: metric key → (label, unit); per-seed values from :func:`seed_metrics`
METRICS = OrderedDict([
    ("success", ("success (goal, no puff)", "share")),
    ("goal_rate", ("goal rate (puffs allowed)", "share")),
    ("puffs", ("puffs per episode", "count")),
    ("steps_to_goal", ("episode length, successful", "steps")),
    ("space_explored", ("space explored (pooled over the seed's episodes)", "share")),
    ("overlap_mice", ("visitation overlap with the mice", "share")),
    ("wall_following", ("wall-following trajectories", "share")),
    ("waiting", ("waiting at the entrance", "share")),
    ("detected", ("episodes with a predator detection", "share")),
    ("delta_after", ("Δ goal distance 1 s after detection", "arena units")),
    ("retreat", ("P(retreat after detection)", "share")),
])

#: the paper's reported values per condition (Han et al., ICML 2025; "RL" values are given for TD-MPC2)
PAPER = {"goal_rate": {"tdmpc2": 0.80}, "space_explored": {"tdmpc2": 0.213},
         "overlap_mice": {"tdmpc2": 0.209, "vp_tdmpc2": 0.861}, "wall_following": {"tdmpc2": 0.0},
         "waiting": {"tdmpc2": 0.0, "vp_tdmpc2": 0.324}, "steps_to_goal": {"tdmpc2": 7.09, "vp_tdmpc2": (13.89, 14.25)}}

#: the paper's claims about a contrast [a, b]: metric → expected sign of a − b, with the paper's values
CLAIMS = {
    ("vp_tdmpc2", "tdmpc2"): {"overlap_mice": (+1, "20.9 % → 86.1 %"), "waiting": (+1, "0 % → 32.4 %"),
                              "steps_to_goal": (+1, "7.09 → 13.89 steps")},
}


# ---------------------------------------------------------------------------------------------- finding runs
def _norm(value: str):
    try:
        return float(value)
    except ValueError:
        return value.strip("'\"")


def override_map(overrides) -> dict:
    """``["a=1", "b=x"]`` → {"a": 1.0, "b": "x"} (numbers compared as numbers; runtime-only keys dropped)."""
    out = {}
    for o in overrides:
        key, _, value = str(o).partition("=")
        key = key.lstrip("+~")
        if key not in RUNTIME_KEYS:
            out[key] = _norm(value)
    return out


def find_runs(conditions: dict[str, list[str]], seeds, sweep_dir) -> dict[str, dict[int, pathlib.Path | None]]:
    """condition → seed → the run directory whose stored overrides are the condition's plus ``seed=<s>``."""
    index = {}
    for f in pathlib.Path(sweep_dir).glob("*/.hydra/overrides.yaml"):
        key = tuple(sorted(override_map(yaml.safe_load(f.read_text()) or []).items(), key=str))
        index[key] = f.parent.parent
    out = {}
    for name, ovr in conditions.items():
        out[name] = {}
        for s in seeds:
            key = tuple(sorted({**override_map(ovr), "seed": float(s)}.items(), key=str))
            out[name][int(s)] = index.get(key)
    return out


def finished(run: pathlib.Path | None) -> bool:
    if run is None or not (run / "summary.json").exists():
        return False
    try:
        return bool(json.loads((run / "summary.json").read_text()).get("finished"))
    except ValueError:
        return False


# ---------------------------------------------------------------------------------------------- statistics
def seed_metrics(traj: Trajectories, mice_occupancy: torch.Tensor, world: World) -> dict[str, float]:
    """One seed's metric values (see :data:`METRICS`) from its final-evaluation episodes."""
    counts = M.visit_counts(traj, world)
    det = M.detection_response(traj)
    nanmean = lambda v: float(torch.nanmean(v.to(torch.float64))) if len(v) else math.nan  # noqa: E731
    return {"success": nanmean(M.survival(traj)), "goal_rate": nanmean(M.success(traj)),
            "puffs": nanmean(M.puff_count(traj)), "steps_to_goal": nanmean(M.episode_length(traj)),
            "space_explored": M.space_explored(counts),
            "overlap_mice": float(M.histogram_intersection(mice_occupancy, M.occupancy(counts))),
            "wall_following": nanmean(M.wall_following(traj)), "waiting": nanmean(M.waiting(traj)),
            "detected": nanmean(det["detected"]), "delta_after": nanmean(det["delta_after"]),
            "retreat": nanmean(det["retreat"])}


def bootstrap_ci(values, n_resamples: int = 10_000, seed: int = 0, level: float = 0.95) -> tuple[float, list]:
    """(mean, [lo, hi]) of ``values`` (seeds) with a percentile bootstrap CI; NaN values are dropped."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return math.nan, [math.nan, math.nan]
    if v.size == 1:
        return float(v[0]), [math.nan, math.nan]
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, (n_resamples, v.size))].mean(1)
    a = (1 - level) / 2
    return float(v.mean()), [float(np.quantile(means, a)), float(np.quantile(means, 1 - a))]


def contrast(a, b, n_resamples: int = 10_000, seed: int = 0) -> dict:
    """a − b over seed values: difference of means, bootstrap CI, exact permutation p, Mann–Whitney p."""
    a = np.asarray([x for x in a if x is not None and math.isfinite(x)], dtype=np.float64)
    b = np.asarray([x for x in b if x is not None and math.isfinite(x)], dtype=np.float64)
    if a.size < 2 or b.size < 2:
        return {"diff": (float(a.mean() - b.mean()) if a.size and b.size else math.nan),
                "ci": [math.nan, math.nan], "p_permutation": math.nan, "p_mannwhitney": math.nan,
                "n": [int(a.size), int(b.size)]}
    rng = np.random.default_rng(seed)
    da = a[rng.integers(0, a.size, (n_resamples, a.size))].mean(1)
    db = b[rng.integers(0, b.size, (n_resamples, b.size))].mean(1)
    lo, hi = np.quantile(da - db, [0.025, 0.975])
    obs = a.mean() - b.mean()
    pooled = np.concatenate([a, b])
    diffs = []
    for idx in itertools.combinations(range(pooled.size), a.size):       # exact: every relabelling
        mask = np.zeros(pooled.size, dtype=bool)
        mask[list(idx)] = True
        diffs.append(pooled[mask].mean() - pooled[~mask].mean())
    diffs = np.asarray(diffs)
    p_perm = float(np.mean(np.abs(diffs) >= abs(obs) - 1e-12))
    p_mw = float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue) if np.ptp(pooled) > 0 else 1.0
    return {"diff": float(obs), "ci": [float(lo), float(hi)], "p_permutation": p_perm, "p_mannwhitney": p_mw,
            "n": [int(a.size), int(b.size)]}


def verdict(c: dict, sign: int) -> str:
    lo, hi = c["ci"]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "inconclusive"
    if (sign > 0 and lo > 0) or (sign < 0 and hi < 0):
        return "reproduced"
    if (sign > 0 and hi < 0) or (sign < 0 and lo > 0):
        return "contradicted"
    return "inconclusive"


def iqm_curve(per_seed: list[dict[int, float]], n_resamples: int = 2000, seed: int = 0) -> dict:
    """Interquartile mean over seeds at each evaluation step, with a 95 % bootstrap CI over seeds
    (``scipy.stats.trim_mean(·, 0.25)``; with < 4 seeds nothing is trimmed and it is the mean)."""
    steps = sorted(set.intersection(*(set(d) for d in per_seed))) if per_seed else []
    rng = np.random.default_rng(seed)
    out = {"step": steps, "iqm": [], "lo": [], "hi": []}
    for s in steps:
        v = np.asarray([d[s] for d in per_seed], dtype=np.float64)
        out["iqm"].append(float(stats.trim_mean(v, 0.25)))
        boots = stats.trim_mean(v[rng.integers(0, v.size, (n_resamples, v.size))], 0.25, axis=1)
        out["lo"].append(float(np.quantile(boots, 0.025)))
        out["hi"].append(float(np.quantile(boots, 0.975)))
    return out


def _read_eval(run: pathlib.Path) -> list[dict]:
    with open(run / "eval.csv") as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


# ---------------------------------------------------------------------------------------------- writing
def _git_commit(root: pathlib.Path) -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _fmt(v, unit: str) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{100 * v:.1f} %" if unit == "share" else f"{v:.2f}"


def learning_curves_figure(curves: dict, path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("success", "success (goal, no puff)"), ("goal_rate", "goal rate"), ("return", "return")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4))
    for ax, (k, label) in zip(axes, keys):
        for name, c in curves.items():
            if k not in c or not c[k]["step"]:
                continue
            ax.plot(c[k]["step"], c[k]["iqm"], label=name, lw=1.6)
            ax.fill_between(c[k]["step"], c[k]["lo"], c[k]["hi"], alpha=0.18)
        ax.set_xlabel("env steps")
        ax.set_title(f"{label}: IQM over seeds, 95 % CI", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_study(study: dict, conditions: dict[str, list[str]], sweep_dir, out_dir, command: str = "",
                preset: str = "", wall_s: float | None = None, n_resamples: int = 10_000, report: bool = True,
                load_log=None, runs_commit: str | None = None) -> dict:
    """Write ``out_dir`` (see the module docstring) from the finished runs of ``study``; conditions or seeds whose
    runs have not finished are listed as missing. Returns {"expected", "complete", "missing", "summary"}."""
    from .report import write_report

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in study["seeds"]]
    runs = find_runs(conditions, seeds, sweep_dir)
    mice = load_mouse(None)
    world = World.load(mice.meta.get("world", "21_05"))
    mice_occ = M.occupancy(M.visit_counts(mice, world))
    summary: dict = {"study": study["name"], "title": study.get("title", study["name"]), "preset": preset,
                     "unit": "seed", "ci": 0.95, "conditions": {}, "contrasts": [], "curves": {}, "missing": []}
    pooled: OrderedDict[str, Trajectories] = OrderedDict()
    per_seed_values: dict[str, dict[str, list]] = {}
    timing = []
    for idx, (name, by_seed) in enumerate(runs.items()):
        done = {s: r for s, r in by_seed.items() if finished(r)}
        summary["missing"] += [f"{name} seed {s}" for s in by_seed if s not in done]
        if not done:
            continue
        trajs, values, curves_raw, steps = [], {k: [] for k in METRICS}, [], []
        for s, run in sorted(done.items()):
            tr = Trajectories.load(run / "rollouts.traj.pt")
            tr.meta["seed"] = s
            for info in tr.meta["episodes"]:
                info["unit"] = str(s)
            trajs.append(tr)
            for k, v in seed_metrics(tr, mice_occ, world).items():
                values[k].append(v)
            rows = _read_eval(run)
            curves_raw.append(rows)
            info = json.loads((run / "summary.json").read_text())
            steps.append(int(info["step"]))
            cfg_time = (run / ".hydra" / "config.yaml").stat().st_mtime
            end = (run / "summary.json").stat().st_mtime
            timing.append({"condition": name, "seed": s, "train_s": float(info.get("wall_s", 0.0)),
                           "total_s": end - cfg_time, "start": cfg_time, "end": end, "run": run.name})
        cond = {"seeds": sorted(done), "env_steps": int(min(steps)), "runs": [done[s].name for s in sorted(done)],
                "overrides": conditions[name], "metrics": {}}
        for j, (k, v) in enumerate(values.items()):
            mean, interval = bootstrap_ci(v, n_resamples, seed=100 * idx + j)
            cond["metrics"][k] = {"mean": mean, "ci": interval, "per_seed": v}
        summary["conditions"][name] = cond
        per_seed_values[name] = values
        summary["curves"][name] = {
            k: iqm_curve([{int(r["step"]): r[k] for r in rows if k in r} for rows in curves_raw], seed=idx)
            for k in ("success", "goal_rate", "return", "puffs")}
        cat = Trajectories.cat(trajs) if len(trajs) > 1 else trajs[0]
        cat.meta["condition"] = name
        pooled[name] = cat
    for a, b in study.get("contrasts", []):
        if a not in per_seed_values or b not in per_seed_values:
            continue
        claims = CLAIMS.get((a, b), {})
        for k in METRICS:
            c = contrast(per_seed_values[a][k], per_seed_values[b][k], n_resamples)
            entry = {"a": a, "b": b, "metric": k, **c}
            if k in claims:
                entry["paper"] = claims[k][1]
                entry["verdict"] = verdict(c, claims[k][0])
            summary["contrasts"].append(entry)
    if report and pooled:
        pooled["mice"] = mice
        write_report(pooled, out_dir, reference="mice", n_resamples=min(n_resamples, 2000),
                     title=f"micebench: {summary['title']}",
                     inputs={n: f"final evaluation of seeds {summary['conditions'][n]['seeds']} "
                                f"(runs {', '.join(summary['conditions'][n]['runs'])})" for n in summary["conditions"]}
                     | {"mice": "the two shipped real mouse episodes"})
        learning_curves_figure(summary["curves"], out_dir / "figures" / "learning_curves.png")
    summary["timing"] = timing
    write_json(out_dir / "summary.json", summary)
    summary["runs_commit"] = runs_commit
    _write_readme(study, summary, out_dir, command, preset, wall_s, timing, load_log)
    expected = len(conditions) * len(seeds)
    return {"expected": expected, "complete": expected - len(summary["missing"]), "missing": summary["missing"],
            "summary": summary}


def _load_stats(load_log, t0: float, t1: float) -> str:
    if load_log is None or not pathlib.Path(load_log).exists():
        return f"1-min load average when this report was written: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    times, vals = [], []
    for line in pathlib.Path(load_log).read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and t0 <= float(parts[0]) <= t1:
            times.append(float(parts[0]))
            vals.append(float(parts[1]))
    if not vals:
        return "no load samples in the runs' time window"
    every = f" every {np.median(np.diff(times)):.0f} s" if len(times) > 1 else ""
    return (f"1-min load average sampled{every} while the runs trained: mean {np.mean(vals):.2f}, "
            f"max {np.max(vals):.2f} on {os.cpu_count()} cores ({len(vals)} samples)")


def _paper_fmt(v, unit) -> str:
    if v is None:
        return "–"
    if isinstance(v, tuple):
        return "–".join(_paper_fmt(x, unit) for x in v)
    return _fmt(v, unit)


def headline_table(summary: dict, a: str = "vp_tdmpc2", b: str = "tdmpc2") -> list[str]:
    """Markdown rows: the paper's value and ours (mean [95 % CI] over seeds) for ``b`` and ``a``, the difference
    a − b with its CI, and whether the paper's direction is reproduced (for the metrics the paper contrasts)."""
    conds = summary["conditions"]
    if a not in conds or b not in conds:
        return []
    contrasts = {c["metric"]: c for c in summary["contrasts"] if c["a"] == a and c["b"] == b}
    rows = [f"| metric | paper: {b} | ours: {b} | paper: {a} | ours: {a} | ours: {a} − {b} | paper's direction |",
            "|---|---:|---:|---:|---:|---:|---|"]
    for k in ("goal_rate", "success", "steps_to_goal", "overlap_mice", "waiting", "wall_following",
              "space_explored", "puffs"):
        label, unit = METRICS[k]

        def ours(name, k=k, unit=unit):
            m = conds[name]["metrics"][k]
            return f"{_fmt(m['mean'], unit)} [{_fmt(m['ci'][0], unit)}, {_fmt(m['ci'][1], unit)}]"
        c = contrasts.get(k)
        diff = f"{_fmt(c['diff'], unit)} [{_fmt(c['ci'][0], unit)}, {_fmt(c['ci'][1], unit)}]" if c else "–"
        rows.append(f"| {label} | {_paper_fmt(PAPER.get(k, {}).get(b), unit)} | {ours(b)} | "
                    f"{_paper_fmt(PAPER.get(k, {}).get(a), unit)} | {ours(a)} | {diff} | "
                    f"{(c or {}).get('verdict', '–')} |")
    return rows


def _write_readme(study, summary, out_dir, command, preset, wall_s, timing, load_log) -> None:
    root = pathlib.Path(__file__).resolve().parents[1]
    lines = [f"# {summary['title']}", "",
             "Written by `python -m training.reproduce` (statistics: `analysis.study`; seed = unit).", "",
             "```bash", command or f"python -m training.reproduce {study['name']}", "```", "",
             f"* preset: `{preset}`; seeds {study['seeds']}; commit of the training code: "
             f"`{summary.get('runs_commit') or _git_commit(root)}`; of this report: `{_git_commit(root)}`",
             f"* machine: {_cpu_name()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
             f"torch {torch.__version__}"]
    if timing:
        tr = [t["train_s"] for t in timing]
        tot = [t["total_s"] for t in timing]
        lines.append(f"* wall-clock per run: training {np.mean(tr) / 60:.1f} min on average (max "
                     f"{np.max(tr) / 60:.1f}), {np.mean(tot) / 60:.1f} min with evaluations (max {np.max(tot) / 60:.1f}); "
                     f"{len(timing)} runs")
    if wall_s is not None:
        lines.append(f"* wall-clock of the launch that wrote this report: {wall_s / 60:.1f} min")
    window = (min(t["start"] for t in timing), max(t["end"] for t in timing)) if timing else (0.0, 0.0)
    lines.append(f"* CPU load: {_load_stats(load_log, *window)}")
    if summary["missing"]:
        lines.append(f"* **missing** (not finished yet; re-run the command to continue): {', '.join(summary['missing'])}")
    head = headline_table(summary)
    if head:
        lines += ["", "## The paper's central claim: VP-TD-MPC2 against TD-MPC2", "",
                  f"Seeds {summary['conditions']['tdmpc2']['seeds']} vs {summary['conditions']['vp_tdmpc2']['seeds']}; "
                  "verdict from the 95 % CI of the difference (module docstring of `analysis.study`).", "", *head]
    lines += ["", "## Metrics (mean over seeds, 95 % bootstrap CI over seeds)", "",
              "| metric | " + " | ".join(summary["conditions"]) + " |",
              "|---|" + "---:|" * len(summary["conditions"])]
    for k, (label, unit) in METRICS.items():
        cells = []
        for c in summary["conditions"].values():
            m = c["metrics"][k]
            cells.append(f"{_fmt(m['mean'], unit)} [{_fmt(m['ci'][0], unit)}, {_fmt(m['ci'][1], unit)}]")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if summary["contrasts"]:
        lines += ["", "## Contrasts (a − b over seeds)", "",
                  "| a − b | metric | difference [95 % CI] | p (permutation) | p (Mann–Whitney) | paper | verdict |",
                  "|---|---|---:|---:|---:|---|---|"]
        for c in summary["contrasts"]:
            if c["metric"] not in ("success", "goal_rate", "puffs", "steps_to_goal", "overlap_mice", "waiting",
                                   "wall_following", "space_explored"):
                continue
            unit = METRICS[c["metric"]][1]
            lines.append(f"| {c['a']} − {c['b']} | {METRICS[c['metric']][0]} | {_fmt(c['diff'], unit)} "
                         f"[{_fmt(c['ci'][0], unit)}, {_fmt(c['ci'][1], unit)}] | {c['p_permutation']:.2f} | "
                         f"{c['p_mannwhitney']:.2f} | {c.get('paper', '')} | {c.get('verdict', '')} |")
    lines += ["", "Files: `summary.json` (all numbers, per seed), `report.html` (behaviour report vs the real mice, "
              "pooled over seeds, seed-level CIs), `metrics.json` / `metrics.csv`, `figures/` (including "
              "`learning_curves.png`).", ""]
    if (out_dir / "NOTES.md").exists():
        lines += [(out_dir / "NOTES.md").read_text()]
    (out_dir / "README.md").write_text("\n".join(lines))

