"""Study results with the **seed as the unit**: per-seed behaviour metrics, per-condition t-intervals over
seeds, exact permutation tests of the contrasts with the paper's effect sizes, the competence gate, controls, the
mouse reference, a power table, learning curves and the study's report.

A study (``conf/study/<name>.yaml``, run by ``python -m training.reproduce``) maps condition names to the overrides
of their runs (and, optionally, their own seeds: the negative control repeats the baseline on other seeds);
:func:`write_study` finds each (condition, seed) run in the sweep directory by its stored overrides and writes
``results/<study>/``: ``summary.json`` (every number), ``README.md`` and ``report.html`` (the same numbers, with
the figures), ``figures/``.

Statistics (docs/ANALYSIS.md §Statistics):

* a metric's per-seed value is :func:`analysis.metrics.population_metrics` of that seed's evaluation episodes;
* per condition: the mean over seeds with a **95 % t-interval** (mean ± t₀.₉₇₅,ₙ₋₁ · sd / √n; exact coverage for
  normally distributed seed values, unlike a percentile bootstrap over 3 seeds, which is [min, max] and covers
  ≈ 76 %); one sample shows no interval;
* contrast a − b: the difference of means, its Welch 95 % t-interval, an **exact two-sided permutation test** over
  the seed values (every relabelling; Monte-Carlo with 20 000 relabellings above 50 000), and whether the paper's
  effect size lies outside the interval. With 3 seeds per arm the smallest attainable p is 0.1, so nothing can be
  significant at α = 0.05 (4 per arm: 0.029);
* verdict on a paper claim: **reproduced** only when p < 0.05 in the paper's direction *and* the baseline passes
  the competence gate (:func:`competence_gate`); a baseline outside the gate gives "baseline not in the paper's
  regime"; otherwise "contradicted" (p < 0.05 the other way), "paper's effect excluded" (the interval excludes the
  paper's effect) or "inconclusive";
* power: seeds per arm for 80 % power of a two-sided t-test at α = 0.05 at the observed between-seed spread.
"""
from __future__ import annotations

import csv
import html
import json
import math
import os
import pathlib
import platform
import subprocess
from collections import OrderedDict

import numpy as np
import torch

from cellworld.mouse import load_mouse
from cellworld.trajectory import Trajectories
from cellworld.world import World

from . import metrics as M
from .jsonio import write_json
from .statistics import ALPHA, GATE, competence_gate, contrast, iqm_curve, seeds_needed, t_interval, verdict
from .stored import RUNTIME_KEYS, load_overrides

#: metric key → (label, unit); per-seed values from :func:`analysis.metrics.population_metrics`
METRICS = OrderedDict([
    ("success", ("success (goal without a puff; the paper's)", "share")),
    ("goal_rate", ("goal rate (puffs allowed)", "share")),
    ("puffs", ("puffs per episode", "count")),
    ("episode_length", ("episode length, successful, 5–50 steps (the paper's)", "steps")),
    ("n_length", ("episodes in the 5–50 filter", "count")),
    ("episode_length_all", ("episode length, successful, unfiltered", "steps")),
    ("space_explored", ("space explored per episode, averaged (the paper's)", "share")),
    ("space_explored_pooled", ("space explored, pooled over matched N episodes", "share")),
    ("space_explored_pooled_30", ("space explored, pooled over a seed's 30 episodes (earlier reports)", "share")),
    ("overlap_jaccard", ("coverage overlap: Jaccard of visited cells (primary)", "share")),
    ("overlap_mice_cells", ("share of the mice's cells the agent visits", "share")),
    ("overlap_agent_cells", ("share of the agent's cells the mice visit", "share")),
    ("occupancy_intersection", ("time-weighted occupancy intersection Σ min (secondary)", "share")),
    ("wall_following", ("wall-following trajectories", "share")),
    ("waiting", ("waiting at the entrance", "share")),
    ("detected", ("episodes with a predator detection", "share")),
    ("delta_after", ("Δ goal distance 1 s after detection", "arena units")),
    ("retreat", ("P(retreat after detection)", "share")),
])
#: metrics tested in every contrast
CONTRAST_METRICS = ("success", "goal_rate", "puffs", "episode_length", "episode_length_all", "space_explored",
                    "overlap_jaccard", "occupancy_intersection", "wall_following", "waiting")
#: metrics of the power table
POWER_METRICS = ("success", "episode_length", "overlap_jaccard", "waiting")
#: metrics whose controls are checked against the trained conditions (closeness to the mouse reference)
FLAG_METRICS = ("success", "episode_length", "episode_length_all", "space_explored", "space_explored_pooled",
                "overlap_jaccard", "overlap_mice_cells", "overlap_agent_cells", "occupancy_intersection",
                "wall_following", "waiting")

#: the paper's reported values (Han et al., ICML 2025), each under the metric of the same definition; columns
#: ``tdmpc2`` (the paper's "RL" / TD-MPC2) and ``vp_tdmpc2``. Overlap: the paper's "coverage overlap" (no formula
#: given; our reading is the Jaccard of visited cells, docs/ANALYSIS.md §Coverage overlap)
PAPER = {"success": {"tdmpc2": 0.80}, "space_explored": {"tdmpc2": 0.213},
         "overlap_jaccard": {"tdmpc2": 0.209, "vp_tdmpc2": 0.861}, "wall_following": {"tdmpc2": 0.0},
         "waiting": {"tdmpc2": 0.0, "vp_tdmpc2": 0.324},
         "episode_length": {"tdmpc2": 7.09, "vp_tdmpc2": (13.89, 14.25)}}
#: the paper's published mouse statistics (8 mice, about 1 000 trajectories): a reference row, never recomputed.
#: The length's unit (0.25-s steps or seconds) is not stated
PAPER_MICE = {"success": 0.86, "space_explored": 0.77, "wall_following": 0.70, "waiting": 0.277,
              "episode_length": 14.04}

#: the paper's claims about a contrast (a, b): metric → (expected sign of a − b, the paper's effect a − b, text)
CLAIMS = {
    ("vp_tdmpc2", "tdmpc2"): {"overlap_jaccard": (+1, 0.861 - 0.209, "20.9 % → 86.1 %"),
                              "waiting": (+1, 0.324, "0 % → 32.4 %"),
                              "episode_length": (+1, 13.89 - 7.09, "7.09 → 13.89 steps")},
}

#: fewer mouse episodes than this get a warning: a share's 95 % binomial half-width is ≤ 10 points from ~96 on
MIN_MOUSE_EPISODES = 100

#: the controls of every study: conf/policy option → description (rolled out on the study's evaluation episodes)
CONTROLS = OrderedDict([("still", "never moves (wait at every step)"),
                        ("straight", "runs straight to the goal"),
                        ("random", "uniform random (x, y, wait) actions"),
                        ("cautious", "to the goal, waiting while the visible predator is closer than 0.3")])
DETERMINISTIC = {"still", "straight", "cautious"}


# ---------------------------------------------------------------------------------------------- finding runs
def _norm(value: str):
    """An override's value as compared: numbers as numbers, Hydra's case-insensitive keywords (``true``,
    ``false``, ``null``) in lower case (a multirun stores a swept ``agent.compile=false,true`` as ``False``/``True``),
    anything else unquoted."""
    try:
        return float(value)
    except ValueError:
        return value.lower() if value.lower() in ("true", "false", "null") else value.strip("'\"")


def override_map(overrides) -> dict:
    """``["a=1", "b=x"]`` → {"a": 1.0, "b": "x"} (numbers compared as numbers; runtime-only keys dropped)."""
    out = {}
    for o in overrides:
        key, _, value = str(o).partition("=")
        key = key.lstrip("+~")
        if key not in RUNTIME_KEYS:
            out[key] = _norm(value)
    return out


def find_runs(conditions: dict[str, list[str]], seeds, *dirs) -> dict[str, dict[int, pathlib.Path | None]]:
    """condition → seed → the run directory whose stored overrides are the condition's plus ``seed=<s>``
    (``seeds``: one list for every condition, or condition → its seeds), looked up in ``dirs`` (a sweep
    directory, then e.g. a study's committed-run store): the first one where that run finished, else the first
    that holds it. Stored overrides are read as data (:func:`analysis.stored.load_overrides`)."""
    indexes = []
    for d in dirs:
        index = {}
        for f in pathlib.Path(d).glob("*/.hydra/overrides.yaml"):
            index[tuple(sorted(override_map(load_overrides(f)).items(), key=str))] = f.parent.parent
        indexes.append(index)
    out = {}
    for name, ovr in conditions.items():
        out[name] = {}
        for s in (seeds[name] if isinstance(seeds, dict) else seeds):
            key = tuple(sorted({**override_map(ovr), "seed": float(s)}.items(), key=str))
            found = [i[key] for i in indexes if key in i]
            out[name][int(s)] = next((r for r in found if finished(r)), found[0] if found else None)
    return out


def finished(run: pathlib.Path | None) -> bool:
    if run is None or not (run / "summary.json").exists():
        return False
    try:
        return bool(json.loads((run / "summary.json").read_text()).get("finished"))
    except ValueError:
        return False


# ---------------------------------------------------------------------------------------------- statistics
# ---------------------------------------------------------------------------------------------- inputs
def seeds_of(study: dict, name: str) -> list[int]:
    """The seeds of a condition: its own (``seeds_of`` in the study, e.g. the negative control) or the study's."""
    return [int(s) for s in (study.get("seeds_of") or {}).get(name, study["seeds"])]


def mouse_reference(paths=None) -> tuple[Trajectories, str]:
    """The mouse episodes of the reference (``paths``: the user's Episode JSON files or folders, as ``data.paths``;
    None: every episode the project ships) and a description with their number."""
    mice = load_mouse(None if not paths else [str(p) for p in paths])
    subjects = sorted({str(i.get("subject")) for i in mice.meta["episodes"]})
    where = "the episodes shipped in cellworld/data/mice" if not paths else ", ".join(map(str, paths))
    return mice, f"{len(mice)} real episode(s) of {len(subjects)} mouse/mice ({', '.join(subjects)}) from {where}"


def mouse_warning(n: int) -> str | None:
    if n >= MIN_MOUSE_EPISODES:
        return None
    return (f"only {n} mouse episode(s) (threshold {MIN_MOUSE_EPISODES}: below it a share's 95 % binomial "
            f"half-width exceeds 10 points): the mouse column is an illustration, not a stand-in for the paper's "
            f"mice (8 mice, about 1 000 trajectories; their published values are the 'mice, published' column)")


def control_rollouts(env_cfg: dict, eval_cfg: dict, seeds, names=tuple(CONTROLS)
                     ) -> OrderedDict[str, dict[int, Trajectories]]:
    """The controls (:data:`CONTROLS`) on the runs' evaluation episodes (same env options, ``episode_mode=
    terminate``, the same eval seed and episode count); the random control once per study seed (its policy's
    generator), the deterministic ones once (one sample: their episodes would be identical for every seed).
    ``env_cfg``/``eval_cfg``: the runs' ``env`` and ``eval`` config nodes (:func:`training.reproduce.eval_setup`)."""
    from omegaconf import OmegaConf

    from cellworld import BotEvadeEnv
    from cellworld.demo import make_policy
    from cellworld.policies import SCHEMAS
    from cellworld.trajectory import record_episodes

    options = {k: v for k, v in env_cfg.items() if k != "_target_"}
    n = int(eval_cfg["episodes"] if eval_cfg.get("num_envs") is None else eval_cfg["num_envs"])  # as the trainer

    out: OrderedDict[str, dict[int, Trajectories]] = OrderedDict()
    for name in names:
        node = OmegaConf.structured(SCHEMAS[("policy", name)])
        out[name] = {}
        for s in ([int(eval_cfg["seed"])] if name in DETERMINISTIC else [int(x) for x in seeds]):
            env = BotEvadeEnv(**{**options, "num_envs": n, "device": "cpu", "episode_mode": "terminate"})
            act = make_policy(node, n, torch.Generator().manual_seed(s))

            def policy(td, act=act):
                td.set("action", act(td.get("observation")))
                return td
            tr = record_episodes(env, policy, int(eval_cfg["episodes"]), seed=int(eval_cfg["seed"]), condition=name,
                                 source="scripted", notes=f"control {name}: {CONTROLS[name]}")
            tr.meta["seed"] = s
            out[name][s] = tr
    return out


def straight_on_validation(env_cfg: dict, eval_cfg: dict) -> float:
    """The straight-to-goal control's success on the runs' validation episodes (``eval.validation_episodes`` from
    ``eval.validation_seed``, the episodes of their learning curve): the competence gate's anchor
    (:func:`analysis.statistics.gate_threshold`)."""
    ev = {**eval_cfg, "seed": eval_cfg["validation_seed"], "episodes": eval_cfg["validation_episodes"]}
    tr = next(iter(control_rollouts(env_cfg, ev, [0], names=("straight",))["straight"].values()))
    return float(M.success(tr).float().mean())


def per_seed_values(trajs: dict[int, Trajectories], mice_ref, world, matched_n: int) -> dict[str, list]:
    """metric → [value per seed] (seeds in sorted order) of :func:`analysis.metrics.population_metrics`."""
    values: dict[str, list] = {}
    for s in sorted(trajs):
        for k, v in M.population_metrics(trajs[s], mice_ref, world, matched_n, seed=s).items():
            values.setdefault(k, []).append(v)
    return values


BOUNDS = {"share": (0.0, 1.0), "count": (0.0, math.inf), "steps": (0.0, math.inf)}


def summarize(values: dict[str, list]) -> dict[str, dict]:
    """metric → {"mean", "ci", "n", "sd", "per_seed"} (:func:`t_interval` over seeds, within the unit's bounds)."""
    bounds = lambda k: BOUNDS.get(METRICS.get(k, ("", ""))[1], (-math.inf, math.inf))  # noqa: E731
    return {k: {**t_interval(v, bounds=bounds(k)), "per_seed": [None if x is None or not math.isfinite(x) else x
                                                                for x in v]}
            for k, v in values.items()}


def _read_eval(run: pathlib.Path) -> list[dict]:
    with open(run / "eval.csv") as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(f)]


def gate_from_evals(rows_per_seed: list[list[dict]], straight: float | None = None) -> dict:
    """:func:`competence_gate` from each seed's eval.csv rows (the seed mean per evaluation step); ``straight``: the
    straight runner's success on the same validation episodes (:func:`straight_on_validation`)."""
    steps = sorted(set.intersection(*(set(int(r["step"]) for r in rows) for rows in rows_per_seed)))
    by = [{int(r["step"]): r for r in rows} for rows in rows_per_seed]
    succ = [float(np.mean([b[s]["success"] for b in by])) for s in steps]
    key = "median_steps_to_goal" if all("median_steps_to_goal" in b[s] for b in by for s in steps) else "steps_to_goal"
    stg = [float(np.nanmean([b[s].get(key, math.nan) for b in by])) if any(math.isfinite(b[s].get(key, math.nan))
           for b in by) else math.nan for s in steps]
    return competence_gate(succ, stg, straight) | {"steps_column": key, "eval_steps": steps[-GATE["evals"]:]}


# ---------------------------------------------------------------------------------------------- the summary
def analyse(study: dict, conditions: dict[str, dict], controls: dict[str, dict], mice: dict, gates: dict) -> dict:
    """Contrasts, verdicts, power and control flags of a study from its per-condition summaries.

    Args:
        conditions / controls: name → {"metrics": :func:`summarize` output, ...}.
        mice: {"metrics": the mouse reference's values (one sample), ...}.
        gates: baseline condition → :func:`competence_gate` output.
    Returns: {"contrasts", "power", "flags"}.
    """
    contrasts, power = [], []
    pairs = [(a, b, False) for a, b in study.get("contrasts", [])]
    if study.get("negative_control"):
        pairs.append((*study["negative_control"], True))
    for a, b, negative in pairs:
        if a not in conditions or b not in conditions:
            continue
        claims = CLAIMS.get((a, b), {})
        gate = gates.get(b, {}).get("passed")
        for k in CONTRAST_METRICS:
            ma, mb = conditions[a]["metrics"].get(k), conditions[b]["metrics"].get(k)
            if ma is None or mb is None:
                continue
            sign, effect, text = claims.get(k, (None, None, ""))
            c = contrast(ma["per_seed"], mb["per_seed"], effect)
            entry = {"a": a, "b": b, "metric": k, **c, "negative_control": negative, "baseline_gate": gate}
            if sign is not None:
                entry |= {"paper": text, "verdict": verdict(c, sign, gate)}
            if negative:
                entry["verdict"] = ("fails: the instrument separates the baseline from itself"
                                    if math.isfinite(c["p_permutation"]) and c["p_permutation"] < ALPHA else
                                    "passes (p ≥ 0.05)")
            contrasts.append(entry)
            if not negative and k in POWER_METRICS:
                power.append({"a": a, "b": b, "metric": k, "sd_a": ma["sd"], "sd_b": mb["sd"],
                              "observed": c["diff"], "seeds_observed": seeds_needed(ma["sd"], mb["sd"], c["diff"]),
                              "paper_effect": effect,
                              "seeds_paper": seeds_needed(ma["sd"], mb["sd"], effect) if effect is not None else None})
    flags = {}
    trained = [c["metrics"] for c in conditions.values()]
    for k in FLAG_METRICS:
        ref = mice["metrics"].get(k, {}).get("mean")
        if ref is None or not math.isfinite(ref):
            continue
        dist = [abs(t[k]["mean"] - ref) for t in trained if k in t and math.isfinite(t[k]["mean"])]
        if not dist:
            continue
        beat = [n for n, c in controls.items() if k in c["metrics"] and math.isfinite(c["metrics"][k]["mean"])
                and abs(c["metrics"][k]["mean"] - ref) < min(dist)]
        if beat:
            flags[k] = beat
    return {"contrasts": contrasts, "power": power, "flags": flags}


# ---------------------------------------------------------------------------------------------- tables
def _fmt(v, unit: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (tuple, list)):
        return "–".join(_fmt(x, unit) for x in v)
    if unit == "count" and float(v).is_integer():
        return f"{int(v)}"
    return f"{100 * v:.1f} %" if unit == "share" else f"{v:.2f}"


def _cell(m: dict | None, unit: str) -> str:
    """``mean [lo, hi]`` (t-interval) or the value alone for one sample."""
    if m is None:
        return "–"
    s = _fmt(m["mean"], unit)
    return s + (f" [{_fmt(m['ci'][0], unit)}, {_fmt(m['ci'][1], unit)}]" if m.get("ci") else "")


def _diff(v, unit: str) -> str:
    if v is None or not math.isfinite(v):
        return "–"
    return f"{100 * v:+.1f} pts" if unit == "share" else f"{v:+.2f}"


def tables(summary: dict, which: str = "metrics") -> list[tuple[str, str, list[str], list[list[str]]]]:
    """The study's tables as (title, note, header, rows): one source for README.md and report.html."""
    conds, ctrls, mice = summary["conditions"], summary["controls"], summary["mice"]
    out = []
    n_mice = mice["n_episodes"]
    head = (["metric", "mice, published (paper)", f"mice, {n_mice} shipped episode(s)", "paper: TD-MPC2",
             "paper: VP-TD-MPC2"] + list(conds) + [f"control: {n}" for n in ctrls] + ["note"])
    rows = []
    keys = [k for k in summary["metrics"] if any(k in c.get(which, {}) for c in conds.values())]
    for k in keys:
        label, unit = summary["metrics"][k]
        row = [label, _fmt(PAPER_MICE.get(k), unit), _cell(mice["metrics"].get(k), unit),
               _fmt(PAPER.get(k, {}).get("tdmpc2"), unit), _fmt(PAPER.get(k, {}).get("vp_tdmpc2"), unit)]
        row += [_cell(c.get(which, {}).get(k), unit) for c in conds.values()]
        row += [_cell(c["metrics"].get(k), unit) for c in ctrls.values()]
        note = []
        if k in summary["flags"]:
            note.append(f"**not informative for this mouse reference**: {', '.join(summary['flags'][k])} "
                        "closer to the mice than every trained condition")
        if k in summary.get("not_recomputed", {}):
            note.append("trained conditions: not recomputable from the committed outputs")
        row.append("; ".join(note))
        rows.append(row)
    ck = summary["checkpoint"] if which == "metrics" else "best"
    out.append((f"Metrics ({ck} checkpoint)",
                f"Mean over seeds [95 % t-interval over seeds]; one sample (the mice, the deterministic controls): "
                f"the value alone. Pooled quantities at matched N = {summary['matched_n']} episodes per side. "
                "A paper value stands only in the row of the metric with its definition.", head, rows))
    if which != "metrics":
        return out
    word = {True: "passes", False: "fails", None: "undecided"}
    g_rows = [[b, _fmt(g["success"], "share"), _fmt(g.get("straight"), "share"), _fmt(g.get("needed"), "share"),
               _fmt(g["median_steps"], "steps"), str(g["evals"]), word[g["passed"]],
               word[g.get("passed_absolute", g["passed"])]] for b, g in summary["gate"].items()]
    out.append(("Competence gate of the baselines",
                f"The paper's regime: over the last {GATE['evals']} evaluations (mean over seeds), success ≥ "
                f"min({GATE['success']:.2f}, the straight runner's success on the same validation episodes − "
                f"{GATE['margin']:.2f}) and median steps to the goal ≤ {GATE['steps']:.0f} (docs/ANALYSIS.md "
                "§Statistics: why the straight runner anchors it). A contrast with a baseline that fails it gets "
                "\"baseline not in the paper's regime\", never a verdict on the mechanism. The last column: the same "
                f"gate at the fixed {GATE['success']:.2f}, the rule before the anchor.",
                ["baseline", "success, last evaluations", "straight runner, same episodes", "needed",
                 "median steps to goal", "evaluations", "gate", f"gate at {GATE['success']:.2f}"], g_rows))
    c_rows = []
    for c in summary["contrasts"]:
        unit = summary["metrics"][c["metric"]][1]
        ci = f"[{_diff(c['ci'][0], unit)}, {_diff(c['ci'][1], unit)}]" if c["ci"] else "–"
        paper = "" if c["paper_effect"] is None else f"{c['paper']} ({_diff(c['paper_effect'], unit)})"
        excl = {None: "", True: "yes", False: "no"}[c["paper_excluded"]] if c["paper_effect"] is not None else ""
        p = f"{c['p_permutation']:.3f}" if math.isfinite(c["p_permutation"]) else "–"
        name = f"{c['a']} − {c['b']}" + (" (negative control)" if c["negative_control"] else "")
        c_rows.append([name, summary["metrics"][c["metric"]][0], _diff(c["diff"], unit), ci, p, paper, excl,
                       c.get("verdict", "")])
    out.append(("Contrasts (a − b over seeds)",
                "Difference of the seed means, its 95 % Welch t-interval, the exact two-sided permutation p over "
                "the seed values (α = 0.05); whether the interval excludes the paper's effect; the verdict on the "
                "paper's claims.",
                ["a − b", "metric", "difference", "95 % interval", "p (permutation)", "paper's effect",
                 "paper's effect excluded", "verdict"], c_rows))
    p_rows = []
    for r in summary["power"]:
        unit = summary["metrics"][r["metric"]][1]
        fmt_n = lambda n: "–" if n is None else (">1000" if n > 1000 else str(n))  # noqa: E731
        p_rows.append([f"{r['a']} − {r['b']}", summary["metrics"][r["metric"]][0],
                       f"{_fmt(r['sd_a'], unit)} / {_fmt(r['sd_b'], unit)}", _diff(r["observed"], unit),
                       fmt_n(r["seeds_observed"]), _diff(r["paper_effect"], unit) if r["paper_effect"] else "–",
                       fmt_n(r["seeds_paper"])])
    out.append(("Power: seeds per arm needed",
                "For 80 % power of a two-sided t-test at α = 0.05 with the observed between-seed standard "
                "deviations (at least 4 per arm, the fewest at which an exact permutation test can reach p < 0.05).",
                ["contrast", "metric", "between-seed sd (a / b)", "observed effect", "seeds for it",
                 "paper's effect", "seeds for it"], p_rows))
    return out


def tables_md(tabs) -> list[str]:
    lines = []
    for title, note, head, rows in tabs:
        lines += ["", f"## {title}", "", note, "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head), *("| " + " | ".join(r) + " |" for r in rows)]
    return lines


def tables_html(tabs) -> str:
    md = lambda s: html.escape(s).replace("**", "")  # noqa: E731
    parts = []
    for title, note, head, rows in tabs:
        parts.append(f"<h2>{html.escape(title)}</h2><p class='note'>{md(note)}</p><table><tr>"
                     + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
                     + "".join("<tr>" + "".join(f"<td>{md(c)}</td>" for c in r) + "</tr>" for r in rows) + "</table>")
    return "\n".join(parts)


# ---------------------------------------------------------------------------------------------- helpers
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
        ax.set_title(f"{label}: IQM over seeds, bootstrap band", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_study(study: dict, conditions: dict[str, list[str]], sweep_dir, out_dir, command: str = "",
                preset: str = "", wall_s: float | None = None, report: bool = True, load_log=None,
                runs_commit: str | None = None, mice_paths=None, eval_cfgs: tuple[dict, dict] | None = None,
                store=None) -> dict:
    """Write ``out_dir`` (module docstring) from the finished runs of ``study``; conditions or seeds whose runs
    have not finished are listed as missing. ``eval_cfgs``: the runs' (env, eval) config nodes, on whose
    episodes the controls are evaluated (None: no controls). Both checkpoints are analysed where the runs hold
    them (``last``: ``rollouts.traj.pt``, the final evaluation; ``best``: ``rollouts_best.traj.pt``, the evaluation
    with the best validation success); tables and figures use ``last`` and say so. ``store``: the study's
    committed-run store (:mod:`training.run_store`), read for the runs the sweep directory lacks (a fresh clone has
    no sweep).
    Returns {"expected", "complete", "missing", "summary"}."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = find_runs(conditions, {n: seeds_of(study, n) for n in conditions}, sweep_dir, *([store] if store else []))
    mice, mice_desc = mouse_reference(mice_paths)
    world = World.load(mice.meta.get("world", "21_05"))
    mice_ref = M.reference(mice, world)
    loaded: OrderedDict[str, dict] = OrderedDict()
    missing, timing = [], []
    for name, by_seed in runs.items():
        done = {s: r for s, r in by_seed.items() if finished(r)}
        missing += [f"{name} seed {s}" for s in by_seed if s not in done]
        if not done:
            continue
        entry = {"last": {}, "best": {}, "evals": [], "steps": [], "runs": [done[s].name for s in sorted(done)]}
        for s, run in sorted(done.items()):
            for ck, fname in (("last", "rollouts.traj.pt"), ("best", "rollouts_best.traj.pt")):
                if (run / fname).exists():
                    tr = Trajectories.load(run / fname)
                    tr.meta["seed"] = s
                    entry[ck][s] = tr
            entry["evals"].append(_read_eval(run))
            info = json.loads((run / "summary.json").read_text())
            entry["steps"].append(int(info["step"]))
            cfg_time = (run / ".hydra" / "config.yaml").stat().st_mtime
            end = (run / "summary.json").stat().st_mtime
            timing.append({"condition": name, "seed": s, "train_s": float(info.get("wall_s", 0.0)),
                           "total_s": end - cfg_time, "start": cfg_time, "end": end, "run": run.name})
        loaded[name] = entry
    controls = control_rollouts(*eval_cfgs, study["seeds"]) if loaded and eval_cfgs else {}
    sizes = [len(t) for e in loaded.values() for t in e["last"].values()] + \
            [len(t) for c in controls.values() for t in c.values()]
    matched_n = min([len(mice), *sizes])
    summary = _new_summary(study, preset, matched_n, mice, mice_desc, mice_ref, world)
    for name, e in loaded.items():
        seeds = sorted(e["last"])
        cond = {"seeds": seeds, "env_steps": int(min(e["steps"])), "runs": e["runs"], "overrides": conditions[name],
                "metrics": summarize(per_seed_values(e["last"], mice_ref, world, matched_n))}
        if len(e["best"]) == len(e["last"]):
            cond["metrics_best"] = summarize(per_seed_values(e["best"], mice_ref, world, matched_n))
        summary["conditions"][name] = cond
        summary["curves"][name] = {
            k: iqm_curve([{int(r["step"]): r[k] for r in rows if k in r} for rows in e["evals"]])
            for k in ("success", "goal_rate", "return", "puffs")}
    for name, by_seed in controls.items():
        summary["controls"][name] = {"description": CONTROLS[name], "seeds": sorted(by_seed),
                                     "metrics": summarize(per_seed_values(by_seed, mice_ref, world, matched_n))}
    baselines = dict.fromkeys([b for _, b in study.get("contrasts", [])]
                              + list(study.get("negative_control") or [])[1:])
    straight = straight_on_validation(*eval_cfgs) if loaded and eval_cfgs else None
    summary["gate"] = {b: gate_from_evals(loaded[b]["evals"], straight) for b in baselines if b in loaded}
    summary |= analyse(study, summary["conditions"], summary["controls"], summary["mice"], summary["gate"])
    summary["missing"], summary["timing"], summary["runs_commit"] = missing, timing, runs_commit
    figures = {}
    if report and loaded:
        from .report import make_figures

        pops = OrderedDict((n, Trajectories.cat(list(e["last"].values()))) for n, e in loaded.items())
        pops |= OrderedDict((f"control: {n}", Trajectories.cat(list(c.values()))) for n, c in controls.items())
        pops["mice"] = mice
        figures = make_figures(pops, list(pops), out_dir / "figures")
        learning_curves_figure(summary["curves"], out_dir / "figures" / "learning_curves.png")
        figures["learning_curves"] = [out_dir / "figures" / "learning_curves.png"]
    _write_outputs(study, summary, out_dir, command, wall_s, load_log, figures)
    expected = sum(len(seeds_of(study, n)) for n in conditions)
    return {"expected": expected, "complete": expected - len(missing), "missing": missing, "summary": summary}


def _new_summary(study, preset, matched_n, mice, mice_desc, mice_ref, world) -> dict:
    mice_values = M.population_metrics(mice, mice_ref, world, matched_n)
    return {"study": study["name"], "title": study.get("title", study["name"]), "preset": preset, "unit": "seed",
            "interval": "95 % t-interval over seeds (none for one sample)", "checkpoint": "last",
            "matched_n": matched_n, "metrics": {k: list(v) for k, v in METRICS.items()},
            "conditions": OrderedDict(), "controls": OrderedDict(),
            "mice": {"description": mice_desc, "n_episodes": len(mice), "warning": mouse_warning(len(mice)),
                     "metrics": {k: {"mean": v, "ci": None, "n": 1, "sd": math.nan} for k, v in mice_values.items()}},
            "mice_published": PAPER_MICE, "paper": PAPER, "curves": {}, "gate": {}}


#: committed summaries written before this yardstick: old key → new key of the same definition
OLD_KEYS = {"success": "success", "goal_rate": "goal_rate", "puffs": "puffs", "steps_to_goal": "episode_length_all",
            "overlap_mice": "occupancy_intersection", "wall_following": "wall_following", "waiting": "waiting",
            "detected": "detected", "delta_after": "delta_after", "retreat": "retreat",
            "space_explored": "space_explored_pooled_30"}
NOT_RECOMPUTABLE = {
    "episode_length": "needs each episode's length (the 5–50 filter); the runs kept only the mean",
    "space_explored": "needs each episode's visited cells; the runs kept only the pooled share",
    "space_explored_pooled": "needs the visited cells of a matched number of episodes",
    "overlap_jaccard": "needs the visited cells (set measure); the runs kept only the time-weighted intersection",
    "overlap_mice_cells": "as overlap_jaccard", "overlap_agent_cells": "as overlap_jaccard"}


def remake_study(study: dict, old_summary: dict, out_dir, eval_cfgs: tuple[dict, dict], command: str = "",
                 mice_paths=None) -> dict:
    """Re-make ``out_dir`` from a committed ``summary.json`` written before this yardstick, whose runs' trajectories
    are not committed: the per-seed values of the metrics whose definition did not change are carried over (under
    their new names, :data:`OLD_KEYS`), the rest are listed as not recomputable (:data:`NOT_RECOMPUTABLE`); the
    controls and the mouse reference are computed afresh on the same evaluation episodes; contrasts, gate, power
    and verdicts are recomputed with the new statistics. Existing figures of the trained conditions are kept."""
    out_dir = pathlib.Path(out_dir)
    mice, mice_desc = mouse_reference(mice_paths)
    world = World.load(mice.meta.get("world", "21_05"))
    mice_ref = M.reference(mice, world)
    env_cfg, eval_cfg = eval_cfgs
    controls = control_rollouts(env_cfg, eval_cfg, study["seeds"])
    matched_n = min(len(mice), int(eval_cfg["episodes"]))
    summary = _new_summary(study, old_summary.get("preset", ""), matched_n, mice, mice_desc, mice_ref, world)
    summary["not_recomputed"] = NOT_RECOMPUTABLE
    again = "remade_from" in old_summary            # a summary this function wrote: its keys are already new
    for name, old in old_summary["conditions"].items():
        keys = {k: k for k in old["metrics"]} if again else OLD_KEYS
        values = {new: [math.nan if x is None else x for x in old["metrics"][k]["per_seed"]]
                  for k, new in keys.items() if k in old["metrics"]}
        summary["conditions"][name] = {k: old[k] for k in ("seeds", "env_steps", "runs", "overrides")} | {
            "metrics": summarize(values)}
    for name, by_seed in controls.items():
        values = per_seed_values(by_seed, mice_ref, world, matched_n)
        values["space_explored_pooled_30"] = [M.space_explored(M.visit_counts(by_seed[s], world))
                                              for s in sorted(by_seed)]
        summary["controls"][name] = {"description": CONTROLS[name], "seeds": sorted(by_seed),
                                     "metrics": summarize(values)}
    summary["curves"] = old_summary.get("curves", {})
    straight = straight_on_validation(env_cfg, eval_cfg)
    for b in dict.fromkeys(b for _, b in study.get("contrasts", [])):   # in the study's order
        curve = summary["curves"].get(b, {}).get("success")
        if curve:   # the mean over seeds per evaluation (the committed IQM of 3 seeds is their mean)
            summary["gate"][b] = competence_gate(curve["iqm"], None, straight) | {
                "steps_column": "not recorded in the committed curves", "eval_steps": curve["step"][-GATE["evals"]:]}
    summary |= analyse(study, summary["conditions"], summary["controls"], summary["mice"], summary["gate"])
    summary["missing"] = [m for m in old_summary.get("missing", []) if not m.endswith("(not run)")] + [
        f"{n} seed {s} (not run)" for n in study["conditions"] if n not in old_summary["conditions"]
        for s in seeds_of(study, n)]
    summary["timing"] = old_summary.get("timing", [])
    summary["runs_commit"] = old_summary.get("runs_commit")
    summary["remade_from"] = "the committed summary.json of the earlier yardstick (per-seed values)"
    readme = out_dir / "README.md"
    old_lines = readme.read_text().splitlines() if readme.exists() else []
    if not summary["runs_commit"]:
        import re

        found = re.search(r"commit of the training code: `([0-9a-f]+)`", "\n".join(old_lines))
        summary["runs_commit"] = found.group(1) if found else None
    summary["training_lines"] = old_summary.get("training_lines") or [
        x.replace("* machine:", "* machine (training):", 1) for x in old_lines
        if x.startswith(("* machine:", "* CPU load:"))]
    from .report import make_figures

    pops = OrderedDict((f"control: {n}", Trajectories.cat(list(c.values()))) for n, c in controls.items())
    pops["mice"] = mice
    figures = {f"controls_{k}": [p for p in v if p.suffix == ".png"]
               for k, v in make_figures(pops, list(pops), out_dir / "figures" / "controls").items()}
    for svg in (out_dir / "figures" / "controls").glob("*.svg"):   # the report embeds the PNGs; the SVGs would be
        svg.unlink()                                                # the same megabytes in every re-made study
    figures |= {k: [p] for k in ("density", "trajectories", "episode_length", "detection", "first_steps",
                                 "learning_curves")
                if (p := out_dir / "figures" / f"{k}.png").exists()}
    _write_outputs(study, summary, out_dir, command, None, None, figures)
    return summary


# ---------------------------------------------------------------------------------------------- writing
def _write_outputs(study, summary, out_dir, command, wall_s, load_log, figures) -> None:
    write_json(out_dir / "summary.json", summary)
    tabs = tables(summary)
    if any("metrics_best" in c for c in summary["conditions"].values()):
        tabs += tables(summary, "metrics_best")
    _write_readme(study, summary, out_dir, command, wall_s, load_log, tabs)
    _write_html(summary, out_dir, tabs, figures)


def _preamble(summary) -> list[str]:
    m = summary["mice"]
    lines = [f"Mouse reference: {m['description']}." + (f" **Warning:** {m['warning']}." if m["warning"] else ""),
             "Controls: " + "; ".join(f"{n} ({c['description']})" for n, c in summary["controls"].items()) + ", on the "
             "runs' evaluation episodes (same env options and eval seed); the deterministic ones are one sample.",
             f"Checkpoint of every table and figure: **{summary['checkpoint']}** (the final evaluation); "
             + ("a second table gives the best checkpoint (by validation success)."
                if any("metrics_best" in c for c in summary["conditions"].values()) else
                "the runs hold no best-checkpoint evaluation.")]
    if summary.get("not_recomputed"):
        lines.append("Re-made from the committed per-seed values (the runs' trajectories are not committed): not "
                     "recomputable for the trained conditions: " + "; ".join(
                         f"`{k}` ({v})" for k, v in summary["not_recomputed"].items())
                     + ". The old pooled space explored is kept as `space_explored_pooled_30` (its old name "
                     "`space_explored`), the old time-weighted `overlap_mice` as `occupancy_intersection`, the old "
                     "`steps_to_goal` as `episode_length_all`.")
    if summary["flags"]:
        lines.append("Not informative for this mouse reference (a control is closer to the mice than every trained "
                     "condition): " + ", ".join(f"`{k}` ({', '.join(v)})" for k, v in summary["flags"].items()) + ".")
    return lines


def _write_readme(study, summary, out_dir, command, wall_s, load_log, tabs) -> None:
    root = pathlib.Path(__file__).resolve().parents[1]
    lines = [f"# {summary['title']}", "",
             "Written by `python -m training.reproduce` (statistics: `analysis.study`; seed = unit; definitions: "
             "docs/ANALYSIS.md).", "",
             "```bash", command or f"python -m training.reproduce {study['name']}", "```", "",
             f"* preset: `{summary['preset']}`; seeds {study['seeds']}; commit of the training code: "
             f"`{summary.get('runs_commit') or _git_commit(root)}`; of this report: `{_git_commit(root)}`",
             f"* machine (this report): {_cpu_name()}, {os.cpu_count()} cores, {platform.system()} "
             f"{platform.release()}, torch {torch.__version__}"]
    timing = summary.get("timing") or []
    if timing:
        tr = [t["train_s"] for t in timing]
        tot = [t["total_s"] for t in timing]
        lines.append(f"* wall-clock per run: training {np.mean(tr) / 60:.1f} min on average (max "
                     f"{np.max(tr) / 60:.1f}), {np.mean(tot) / 60:.1f} min with evaluations "
                     f"(max {np.max(tot) / 60:.1f}); "
                     f"{len(timing)} runs")
    if wall_s is not None:
        lines.append(f"* wall-clock of the launch that wrote this report: {wall_s / 60:.1f} min")
    lines += summary.get("training_lines", [])
    if load_log is not None or (timing and not summary.get("remade_from")):
        window = (min(t["start"] for t in timing), max(t["end"] for t in timing)) if timing else (0.0, 0.0)
        lines.append(f"* CPU load: {_load_stats(load_log, *window)}")
    if summary["missing"]:
        lines.append("* **missing** (not finished yet; re-run the command to continue): "
                     + ", ".join(summary["missing"]))
    lines += ["", *(f"* {x}" for x in _preamble(summary)), *tables_md(tabs), "",
              "Files: `summary.json` (every number, per seed), `report.html` (the same tables with the figures), "
              "`figures/`.", ""]
    if (out_dir / "NOTES.md").exists():
        lines += [(out_dir / "NOTES.md").read_text()]
    (out_dir / "README.md").write_text("\n".join(lines))


def _write_html(summary, out_dir, tabs, figures) -> None:
    import base64

    css = ("body{font-family:sans-serif;max-width:1400px;margin:2em auto;color:#111}table{border-collapse:collapse;"
           "font-size:12px}td,th{border:1px solid #999;padding:3px 6px;vertical-align:top}.note{font-size:13px;"
           "color:#333}img{max-width:100%}figcaption{font-size:12px}")
    h = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(summary['title'])}</title>"
         f"<style>{css}</style></head><body><h1>micebench: {html.escape(summary['title'])}</h1>",
         "<ul>" + "".join(f"<li>{html.escape(x).replace('**', '')}</li>" for x in _preamble(summary)) + "</ul>",
         tables_html(tabs), "<h2>Figures</h2>"]
    captions = {"density": "Visitation density of the trained conditions (last checkpoint)",
                "trajectories": "Trajectories of the trained conditions (last checkpoint)",
                "episode_length": "Episode-length histograms (last checkpoint)",
                "learning_curves": "Learning curves: IQM over seeds",
                "detection": "Goal-distance change around the first detection",
                "first_steps": "Positions of steps 1–3"}
    for key, paths in figures.items():
        png = [p for p in paths if pathlib.Path(p).suffix == ".png"]
        if not png:
            continue
        base = key.removeprefix("controls_")
        cap = (f"{captions.get(base, base)} — controls and mice" if key.startswith("controls_") else
               captions.get(key, key))
        if summary.get("remade_from") and not key.startswith("controls_") and key != "learning_curves":
            cap += " (made by the earlier report from the runs' trajectories; its pooled episodes, old definitions)"
        data = base64.b64encode(pathlib.Path(png[0]).read_bytes()).decode("ascii")
        h.append(f"<figure><img alt='{html.escape(cap)}' src='data:image/png;base64,{data}'/>"
                 f"<figcaption>{html.escape(cap)}</figcaption></figure>")
    h.append("<p class='note'>Definitions: docs/ANALYSIS.md of the micebench repository; every number is in "
             "summary.json.</p></body></html>")
    (out_dir / "report.html").write_text("\n".join(h), encoding="utf-8")


def _load_stats(load_log, t0: float, t1: float) -> str:
    """``load_log``: a file, or a list of files (e.g. one per sitting), of 'unix-time load1 ...' lines."""
    paths = [] if load_log is None else [load_log] if isinstance(load_log, (str, pathlib.Path)) else list(load_log)
    paths = [pathlib.Path(p) for p in paths if pathlib.Path(p).exists()]
    if not paths:
        return f"1-min load average when this report was written: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    samples = sorted((float(parts[0]), float(parts[1])) for path in paths for line in path.read_text().splitlines()
                     if len(parts := line.split()) >= 2 and t0 <= float(parts[0]) <= t1)
    if not samples:
        return "no load samples in the runs' time window"
    times, vals = [t for t, _ in samples], [v for _, v in samples]
    every = f" every {np.median(np.diff(times)):.0f} s" if len(times) > 1 else ""
    return (f"1-min load average sampled{every} while the runs trained: mean {np.mean(vals):.2f}, "
            f"max {np.max(vals):.2f} on {os.cpu_count()} cores ({len(vals)} samples)")
