"""Study results with the **seed as the unit**: per-seed behaviour metrics, per-condition t-intervals over
seeds, permutation tests of the contrasts with the paper's effect sizes, the paired competence gate against the
straight runner, the treatment's competence, controls, the mouse reference, a power table, learning curves and the
study's report.

A study (``conf/study/<name>.yaml``, run by ``python -m study.reproduce``) maps condition names to the overrides
of their runs (and, optionally, their own seeds: the negative control repeats the baseline on other seeds);
:func:`write_study` finds each (condition, seed) run in the sweep directory by its stored overrides and writes
``results/<study>/``: ``summary.json`` (every number), ``README.md`` and ``report.html`` (the same numbers, with
the figures), ``figures/``.

Statistics (docs/ANALYSIS.md §Statistics):

* a metric's per-seed value is :func:`analysis.metrics.population_metrics` of that seed's evaluation episodes;
  success also post-stratified to the arena's spawn distribution (:mod:`analysis.spawn`);
* per condition: the mean over seeds with a **95 % t-interval** (mean ± t₀.₉₇₅,ₙ₋₁ · sd / √n; exact coverage for
  normally distributed seed values, unlike a percentile bootstrap over 3 seeds, which is [min, max] and covers
  ≈ 76 %); one sample shows no interval;
* contrast a − b: the difference of means, its Welch 95 % t-interval, a two-sided **permutation test** over the
  seed values (exact up to 50 000 relabellings, else Monte-Carlo over 20 000, and the report says which), and
  whether the paper's effect size lies outside the interval. With 3 seeds per arm the smallest attainable p is
  0.1, so nothing can be significant at α = 0.05 (4 per arm: 0.029);
* one **primary** metric per paper claim (:data:`PRIMARY`), Holm-adjusted across the study's primary tests; the
  other rows are descriptive; the negative control is each row's null spread;
* verdict on a paper claim (:func:`analysis.statistics.verdict`): "baseline not in the paper's regime" when the
  baseline fails the paired gate (:func:`paired_gate`); "treatment not competent" for waiting, length and overlap
  when the treatment's goal rate is not within 10 points of the baseline's (:func:`competence`); "untestable on a
  reference of N mouse episodes" for the overlap while the mice overlap each other below the paper's value; else
  **reproduced** (Holm p < 0.05 in the paper's direction), "contradicted", "paper's effect excluded" or
  "inconclusive";
* power: seeds per arm for 80 % power of a two-sided t-test at α = 0.05 at the pooled between-seed spread, only
  with ≥ 3 seeds per arm.
"""
from __future__ import annotations

import csv
import html
import json
import math
import os
import pathlib
import platform
import re
import subprocess
from collections import OrderedDict

import numpy as np
import torch

from cellworld.mouse import load_mouse
from cellworld.trajectory import Trajectories
from cellworld.world import World

from . import metric_table as MT
from . import metrics as M
from . import spawn as SP
from .jsonio import write_json
from .statistics import (ALPHA, COMPETENCE, GATE, MIN_POWER_SEEDS, NOT_COMPETENT, PAIRED_GATE, competence_gate,
                         contrast, holm, mcnemar,
                         iqm_curve, p_wording, pooled_sd, seeds_needed, straight_gate, t_interval,
                         treatment_competence, verdict)
from .stored import RUNTIME_KEYS, load_overrides


def study_metrics() -> OrderedDict:
    """metric key → [label, unit] of the study's rows, read from the one table when called
    (:mod:`analysis.metric_table`, role "study"); per-seed values from :func:`analysis.metrics.population_metrics`."""
    return OrderedDict((k, [MT.METRIC_TABLE[k].label, MT.METRIC_TABLE[k].unit]) for k in MT.with_role("study"))


#: metrics of every contrast (descriptive unless a claim's primary metric, :data:`PRIMARY`)
CONTRAST_METRICS = tuple(MT.with_role("contrast"))
#: the paper's claims about VP-TD-MPC2 → the one primary metric that tests each (Holm's correction across them)
PRIMARY = MT.claims()
#: claims whose verdict needs a competent treatment (a stalling agent scores on them)
NEEDS_COMPETENCE = tuple(MT.with_role("competence"))
#: metrics of the power table
POWER_METRICS = tuple(MT.with_role("power"))
#: metrics whose controls are checked against the trained conditions (closeness to the mouse reference)
FLAG_METRICS = tuple(MT.with_role("flag"))

#: the paper's reported values (Han et al., ICML 2025), each under the metric of the same definition; columns
#: ``tdmpc2`` (the paper's "RL" / TD-MPC2) and ``vp_tdmpc2``. Overlap: the paper's "coverage overlap" (no formula
#: given; our reading is the Jaccard of visited cells, docs/ANALYSIS.md §Coverage overlap)
PAPER = {k: {c: v for c, v in m.paper.items() if c != "mice"} for k, m in MT.METRIC_TABLE.items()
         if set(m.paper) - {"mice"}}
#: the paper's published mouse statistics (8 mice, about 1 000 trajectories): a reference row, never recomputed.
#: The length's unit (0.25-s steps or seconds) is not stated
PAPER_MICE = MT.paper_values("mice")

#: the paper's claims about a contrast (a, b): metric → (expected sign of a − b, the paper's effect a − b, text)
CLAIMS = {MT.CLAIM_CONTRAST: {k: (c.sign, c.effect, c.text) for k in PRIMARY.values()
                              if (c := MT.METRIC_TABLE[k].claim)}}
#: the paper's treatment value of a claim whose test needs the mouse reference (the overlap): untestable while
#: the mice's overlap with themselves at the same N (the ceiling) is below it
CEILING_CLAIMS = {k: MT.METRIC_TABLE[k].paper[MT.CLAIM_CONTRAST[0]] for k in MT.with_role("ceiling")}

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
    ``env_cfg``/``eval_cfg``: the runs' ``env`` and ``eval`` config nodes (:func:`study.reproduce.eval_setup`)."""
    from cellworld import BotEvadeEnv
    from cellworld.demo import make_policy, policy_node
    from cellworld.trajectory import record_episodes

    options = {k: v for k, v in env_cfg.items() if k != "_target_"}
    n = int(eval_cfg["episodes"] if eval_cfg.get("num_envs") is None else eval_cfg["num_envs"])  # as the trainer

    out: OrderedDict[str, dict[int, Trajectories]] = OrderedDict()
    for name in names:
        node = policy_node(name)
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


def straight_on_validation(env_cfg: dict, eval_cfg: dict, world: World | None = None) -> tuple[float, float]:
    """The straight-to-goal control's success on the runs' validation episodes (``eval.validation_episodes`` from
    ``eval.validation_seed``, the episodes of their learning curve): the old gate's anchor
    (:func:`analysis.statistics.gate_threshold`); and those episodes' share of on-line spawns
    (:mod:`analysis.spawn`)."""
    ev = {**eval_cfg, "seed": eval_cfg["validation_seed"], "episodes": eval_cfg["validation_episodes"]}
    tr = next(iter(control_rollouts(env_cfg, ev, [0], names=("straight",))["straight"].values()))
    world = world or World.load(tr.meta.get("world", "21_05"))
    return float(M.success(tr).float().mean()), float(np.mean(episode_outcomes(tr, world)["on_line"]))


def spawn_summary(arena: dict, summary: dict, eval_cfgs, validation: float | None) -> dict:
    """The arena's spawn distribution beside the evaluation sets' (reported episodes: from the trained runs'
    trajectories, else the controls'; validation episodes: the straight runner's there)."""
    outs = [o for c in summary["conditions"].values() for o in (c.get("episodes") or {}).values()] or [
        o for c in summary["controls"].values() for o in (c.get("episodes") or {}).values()]
    env_cfg, eval_cfg = eval_cfgs
    return {"arena": arena,
            "evaluation": {"seed": int(eval_cfg["seed"]), "episodes": int(eval_cfg["episodes"]),
                           "on_line_share": float(np.mean(outs[0]["on_line"])) if outs else None,
                           "shared_by_every_run": _shared({str(i): o for i, o in enumerate(outs)})},
            "validation": {"seed": int(eval_cfg["validation_seed"]), "episodes": int(eval_cfg["validation_episodes"]),
                           "on_line_share": validation}}


def competences(study: dict, conditions: dict) -> dict:
    """"a − b" → :func:`competence` for every contrast of the study whose arms both have runs; a contrast whose
    treatment has none (or fewer than its pilot's seeds, the study's ``pilot``: condition → seeds) gets
    {"competent": None, "state": why} and no verdict. With a pilot, the arm's competence (on all its seeds: what
    the verdicts read) carries the pilot's own, on the pilot's seeds only, under ``pilot_competence``: the pilot
    decided whether the arm was spent as planned, and more seeds do not rewrite that decision."""
    out = {}
    for a, b in study.get("contrasts", []):
        pilot = [int(x) for x in (study.get("pilot") or {}).get(a, [])]
        done = [int(x) for x in (conditions.get(a) or {}).get("seeds", [])]
        if b not in conditions:
            continue
        if a not in conditions or any(s not in done for s in pilot):
            state = (f"pilot in progress (seeds {', '.join(map(str, pilot))}; "
                     f"{len([s for s in pilot if s in done])} finished): no verdict" if pilot else
                     "no runs yet: no verdict")
            out[f"{a} − {b}"] = {"competent": None, "state": state, "pilot": pilot}
            continue
        c = competence(conditions[a], conditions[b])
        if c is not None and pilot:
            whole, arm = sorted(done) == sorted(pilot), conditions[a]
            episodes = {s: o for s, o in (arm.get("episodes") or {}).items() if int(s) in pilot}
            # without per-episode outcomes (a re-made summary) the pilot's own seeds cannot be judged apart
            p = dict(c) if whole else competence({**arm, "episodes": episodes}, conditions[b]) if episodes else None
            c["pilot"], c["pilot_competence"] = pilot, p
            c["state"] = _pilot_state(pilot, p, whole)
        out[f"{a} − {b}"] = c
    return out


def _pilot_state(pilot: list[int], p: dict | None, whole: bool) -> str:
    """The pilot's decision, in words: whether its seeds passed the competence check (and, once the arm has more
    seeds, on which interval); either way the arm is trained at the paper's α (its result is the finding)."""
    seeds = ", ".join(map(str, pilot))
    if p is None or p.get("competent") is None:
        return f"pilot (seeds {seeds}) finished, competence undecided"
    word = "passed" if p["competent"] else "failed"
    ci = "" if whole or not p.get("ci") else (
        f", goal rate {_diff(p['diff'], 'share')} [{_diff(p['ci'][0], 'share')}, {_diff(p['ci'][1], 'share')}]")
    then = ("the arm is trained as planned" if p["competent"] else
            "the arm is still trained at the paper's α: its result is the finding")
    return f"pilot (seeds {seeds}) {word} the competence check{ci}: {then}"


def per_seed_values(trajs: dict[int, Trajectories], mice_ref, world, matched_n: int,
                    arena: dict | None = None) -> dict[str, list]:
    """metric → [value per seed] (seeds in sorted order) of :func:`analysis.metrics.population_metrics`, and the
    success post-stratified to ``arena``'s spawn distribution (:func:`analysis.spawn.post_stratified`)."""
    values: dict[str, list] = {}
    for s in sorted(trajs):
        row = M.population_metrics(trajs[s], mice_ref, world, matched_n, seed=s)
        if arena is not None:
            ep = episode_outcomes(trajs[s], world)
            row["success_stratified"] = SP.post_stratified(ep["success"], ep["on_line"], arena["on_line_share"])
        for k, v in row.items():
            values.setdefault(k, []).append(v)
    return values


def episode_outcomes(traj: Trajectories, world) -> dict[str, list]:
    """Per evaluation episode (in episode order): success (0/1), goal reached (0/1), steps to the goal (NaN: not
    reached), the predator's spawn cell and whether it lies within the capture radius of the start–goal line."""
    cells = SP.spawn_cells(traj, world)
    line = torch.as_tensor(SP.on_line_cells(world))
    steps = M.episode_length(traj)
    return {"success": M.success(traj).int().tolist(), "goal": M.reached_goal(traj).int().tolist(),
            "steps_to_goal": [float(x) if math.isfinite(x) else None for x in steps.tolist()],
            "spawn_cell": cells.tolist(), "on_line": torch.isin(cells, line).int().tolist()}


def outcomes_of(trajs: dict[int, Trajectories], world) -> dict[str, dict]:
    """seed (as a string: JSON) → :func:`episode_outcomes`."""
    return {str(s): episode_outcomes(trajs[s], world) for s in sorted(trajs)}


def _shared(*outcomes: dict[str, dict]) -> bool:
    """Whether every seed of every arm played the same episodes (the same spawn cells in the same order)."""
    cells = [tuple(o["spawn_cell"]) for out in outcomes for o in out.values()]
    return bool(cells) and len(set(cells)) == 1


def paired_gate(base: dict[str, dict], straight: dict[str, dict]) -> dict | None:
    """:func:`analysis.statistics.straight_gate` of a baseline's per-episode outcomes against the straight
    runner's (both :func:`outcomes_of`); None unless they played the same episodes."""
    if not base or not straight or not _shared(base, straight):
        return None
    s = next(iter(straight.values()))["success"]
    out = straight_gate([o["success"] for o in base.values()], s,
                        [x for o in base.values() for x in o["steps_to_goal"] if x is not None])
    for seed, row in zip(base, out["mcnemar"]):
        row["seed"] = int(seed)
    return out


def vs_straight(conditions: dict, straight: dict[str, dict] | None) -> dict[str, list[dict]]:
    """condition → per seed the McNemar table (:func:`analysis.statistics.mcnemar`) of its last checkpoint's success
    against the straight runner's on the same episodes; conditions that did not play them are left out."""
    out = {}
    if not straight:
        return out
    s = next(iter(straight.values()))["success"]
    for name, c in conditions.items():
        eps = c.get("episodes")
        if eps and _shared(eps, straight):
            out[name] = [{"seed": int(seed), **mcnemar(o["success"], s)} for seed, o in eps.items()]
    return out


def competence(treat: dict, base: dict) -> dict | None:
    """:func:`analysis.statistics.treatment_competence` of two arms' goal reached on their shared episodes (``treat``,
    ``base``: condition summaries with "episodes", :func:`outcomes_of`); without per-episode outcomes (a summary
    re-made from per-seed values) the Welch 95 % interval of the seeds' goal rates, marked ``paired: False``."""
    ta, tb = treat.get("episodes"), base.get("episodes")
    if ta and tb and _shared(ta, tb):
        return treatment_competence([o["goal"] for o in ta.values()], [o["goal"] for o in tb.values()])
    ga, gb = treat["metrics"].get("goal_rate"), base["metrics"].get("goal_rate")
    if ga is None or gb is None:
        return None
    c = contrast(ga["per_seed"], gb["per_seed"])
    if c["ci"] is None:
        return {"treatment": ga["mean"], "baseline": gb["mean"], "diff": c["diff"], "ci": None, "paired": False,
                "competent": None}
    return {"treatment": ga["mean"], "baseline": gb["mean"], "diff": c["diff"], "ci": c["ci"], "paired": False,
            "competent": bool(c["ci"][0] >= -COMPETENCE)}


def tisb_share(run: pathlib.Path) -> dict | None:
    """TISB's achieved negative share of its training batches from ``train.csv`` (column ``negative_share``, the
    last batch before each log row): its mean over training, at 50k env steps and over the last 10 % of the rows,
    and the first step it falls below 0.5; None for a run without the column."""
    path = run / "train.csv"
    if not path.exists():
        return None
    with open(path) as f:
        rows = [(float(r["step"]), float(r["negative_share"])) for r in csv.DictReader(f)
                if r.get("negative_share") not in (None, "")]
    rows = [(t, v) for t, v in rows if math.isfinite(v)]
    if not rows:
        return None
    steps, share = np.asarray(rows).T
    tail = share[-max(1, len(share) // 10):]
    below = steps[share < 0.5 - 1e-9]
    at = lambda t: float(share[np.abs(steps - t).argmin()])  # noqa: E731
    return {"mean": float(share.mean()), "at_50k": at(50_000), "end": float(tail.mean()), "last_step": int(steps[-1]),
            "first_below_half": int(below[0]) if below.size else None}


def run_timing(run: pathlib.Path, evals: list[dict]) -> dict:
    """A finished run's wall-clock from its own records, never from file times (a checkout, a copy or a re-made
    report sets those): ``train_s``, the training (summary.json ``wall_s``, s), and ``total_s``, the training with
    its validation passes (+ eval.csv's ``eval_s`` of each, s; ``evals``: its rows); start-up and the final
    evaluations are in neither."""
    train_s = float(json.loads((run / "summary.json").read_text()).get("wall_s", 0.0))
    return {"train_s": train_s, "total_s": train_s + sum(r.get("eval_s", 0.0) for r in evals)}


def hardware_of(run: pathlib.Path, note: str | None = None) -> str:
    """The one-line hardware of a run (its summary.json's "hardware", :func:`modules.hardware.kind`); ``note``
    (the study's ``hardware_not_recorded``) for a run that predates the record, else "not recorded"."""
    from modules.hardware import kind

    info = json.loads((run / "summary.json").read_text()).get("hardware")
    if info:
        return kind(info)
    return f"not recorded in summary.json; {note}" if note else "not recorded"


BOUNDS = {"share": (0.0, 1.0), "count": (0.0, math.inf), "steps": (0.0, math.inf)}


def summarize(values: dict[str, list]) -> dict[str, dict]:
    """metric → {"mean", "ci", "n", "sd", "per_seed"} (:func:`t_interval` over seeds, within the unit's bounds)."""
    units = {k: unit for k, (_, unit) in study_metrics().items()}    # the study's rows; the rest unbounded
    bounds = lambda k: BOUNDS.get(units.get(k, ""), (-math.inf, math.inf))  # noqa: E731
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
def gate_rule(gate: dict | None) -> bool | None:
    """The gate a verdict obeys: the paired gate against the straight runner. Without per-episode outcomes (a
    report re-made from per-seed values) a baseline that fails the old, looser anchored gate fails (it is far below
    the straight runner); otherwise undecided (None)."""
    gate = gate or {}
    if gate.get("paired"):
        return gate["paired"]["passed"]
    return False if gate.get("passed") is False else None


def _untestable(k: str, mice: dict) -> str | None:
    """The verdict of a claim that the mouse reference cannot test (its ceiling below the paper's value)."""
    if k not in CEILING_CLAIMS:
        return None
    c = mice.get("ceiling") or {}
    value = c.get("jaccard", math.nan)
    if value is not None and math.isfinite(value) and value >= CEILING_CLAIMS[k]:
        return None
    shown = "undefined" if value is None or not math.isfinite(value) else f"{100 * value:.1f} %"
    return (f"untestable on a reference of {mice.get('n_episodes', '?')} mouse episodes (mouse-vs-mouse overlap at "
            f"N = {c.get('n', '?')}: {shown}, below the paper's {100 * CEILING_CLAIMS[k]:.1f} %)")


def analyse(study: dict, conditions: dict[str, dict], controls: dict[str, dict], mice: dict, gates: dict,
            competences: dict | None = None) -> dict:
    """Contrasts, verdicts, power and control flags of a study from its per-condition summaries.

    Args:
        conditions / controls: name → {"metrics": :func:`summarize` output, ...}.
        mice: {"metrics": the mouse reference's values (one sample), "ceiling": {"n", "jaccard"}, ...}.
        gates: baseline condition → {"paired": :func:`paired_gate` output or None, the old gate's keys}.
        competences: "a − b" → :func:`competence` output.
    Returns: {"contrasts", "power", "flags", "flags_baseline"}. Each claim's primary metric (:data:`CLAIMS`) gets
    a Holm-adjusted p over every primary test of the study ("p_holm") and a verdict; every other row is
    descriptive. The negative control's difference is each row's null spread ("null", "outside_null").
    """
    competences = competences or {}
    contrasts, power = [], []
    null: dict[str, dict] = {}
    nc = study.get("negative_control")
    if nc and nc[0] in conditions and nc[1] in conditions:
        for k in CONTRAST_METRICS:
            ma, mb = conditions[nc[0]]["metrics"].get(k), conditions[nc[1]]["metrics"].get(k)
            if ma is None or mb is None:
                continue
            null[k] = contrast(ma["per_seed"], mb["per_seed"])
            contrasts.append({"a": nc[0], "b": nc[1], "metric": k, **null[k], "negative_control": True,
                              "primary": False, "verdict": "null spread (descriptive)"})
    for a, b in study.get("contrasts", []):
        if a not in conditions or b not in conditions:
            continue
        claims = CLAIMS.get((a, b), {})
        gate = gate_rule(gates.get(b))
        comp = (competences.get(f"{a} − {b}") or {}).get("competent")
        for k in CONTRAST_METRICS:
            ma, mb = conditions[a]["metrics"].get(k), conditions[b]["metrics"].get(k)
            if ma is None or mb is None:
                continue
            sign, effect, text = claims.get(k, (None, None, ""))
            c = contrast(ma["per_seed"], mb["per_seed"], effect)
            entry = {"a": a, "b": b, "metric": k, **c, "negative_control": False, "baseline_gate": gate,
                     "primary": sign is not None}
            if sign is not None:
                entry |= {"paper": text, "sign": sign, "claim": next(n for n, m in PRIMARY.items() if m == k),
                          "treatment_competent": comp if k in NEEDS_COMPETENCE else True,
                          "untestable": _untestable(k, mice)}
            if k in null:
                ci = null[k]["ci"]
                entry["null"] = {"diff": null[k]["diff"], "ci": ci}
                entry["outside_null"] = None if ci is None or not math.isfinite(c["diff"]) else bool(
                    not ci[0] <= c["diff"] <= ci[1])
            contrasts.append(entry)
            if k in POWER_METRICS:
                sd = pooled_sd(ma["sd"], ma["n"], mb["sd"], mb["n"])
                if math.isfinite(sd):
                    power.append({"a": a, "b": b, "metric": k, "sd_pooled": sd, "n": [ma["n"], mb["n"]],
                                  "observed": c["diff"], "seeds_observed": seeds_needed(sd, c["diff"]),
                                  "paper_effect": effect,
                                  "seeds_paper": seeds_needed(sd, effect) if effect is not None else None})
    primary = [e for e in contrasts if e["primary"]]
    for e, q in zip(primary, holm([e["p_permutation"] for e in primary])):
        e["p_holm"] = q
        e["verdict"] = verdict(e, e["sign"], e["baseline_gate"], e["treatment_competent"], e["untestable"])
    flags, flags_baseline = {}, {}
    trained = {n: c["metrics"] for n, c in conditions.items()}
    baselines = list(dict.fromkeys(b for _, b in study.get("contrasts", []) if b in conditions))
    for k in FLAG_METRICS:
        ref = mice["metrics"].get(k, {}).get("mean")
        if ref is None or not math.isfinite(ref):
            continue
        dist = {n: abs(t[k]["mean"] - ref) for n, t in trained.items() if k in t and math.isfinite(t[k]["mean"])}
        if not dist:
            continue
        close = {n: abs(c["metrics"][k]["mean"] - ref) for n, c in controls.items()
                 if k in c["metrics"] and math.isfinite(c["metrics"][k]["mean"])}
        beat = [n for n, d in close.items() if d < min(dist.values())]
        if beat:
            flags[k] = beat
        for b in baselines:
            if b in dist and (beat_b := [n for n, d in close.items() if d < dist[b]]):
                flags_baseline.setdefault(k, {})[b] = beat_b
    return {"contrasts": contrasts, "power": power, "flags": flags, "flags_baseline": flags_baseline}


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


def label_unit(summary: dict, k: str) -> tuple[str, str]:
    """(label, unit) of metric ``k``: the one table's (:mod:`analysis.metric_table`), so a re-made report shows
    today's labels; the summary's stored pair only for a key the table no longer has."""
    m = MT.METRIC_TABLE.get(k)
    return (m.label, m.unit) if m is not None else tuple(summary["metrics"][k])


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
        label, unit = label_unit(summary, k)
        row = [label, _fmt(PAPER_MICE.get(k), unit), _cell(mice["metrics"].get(k), unit),
               _fmt(PAPER.get(k, {}).get("tdmpc2"), unit), _fmt(PAPER.get(k, {}).get("vp_tdmpc2"), unit)]
        row += [_cell(c.get(which, {}).get(k), unit) for c in conds.values()]
        row += [_cell(c["metrics"].get(k), unit) for c in ctrls.values()]
        note = []
        if k in summary["flags"]:
            note.append(f"**not informative for this mouse reference**: {', '.join(summary['flags'][k])} "
                        "closer to the mice than every trained condition")
        for b, beat in summary.get("flags_baseline", {}).get(k, {}).items():
            note.append(f"**a control beats the baseline {b}** (closer to the mice): {', '.join(beat)}")
        if k.startswith("overlap_"):
            note.append(ceiling_text(summary["mice"]))
        if k in summary.get("not_recomputed", {}):
            note.append("trained conditions: not recomputable from the committed outputs")
        row.append("; ".join(note))
        rows.append(row)
    ck = summary["checkpoint"] if which == "metrics" else "best"
    out.append((f"Metrics ({ck} checkpoint)",
                f"Mean over seeds [95 % t-interval over seeds]; one sample (the mice, the deterministic controls): "
                f"the value alone. Evaluation set: {eval_set_text(summary)}. Pooled quantities at matched N = "
                f"{summary['matched_n']} episodes per side; 'pooled over all of a seed's evaluation episodes': N = "
                f"{_n_eval(summary)}. A paper value stands only in the row of the metric with its definition; the "
                "paper's 21.3 % (space explored) stands beside the per-episode average its text describes and beside "
                "the pooled share that a 6-step episode's figure can only be.", head, rows))
    if which != "metrics":
        return out
    out += spawn_tables(summary)
    out += gate_tables(summary)
    out += competence_table(summary)
    out += contrast_tables(summary)
    out += mouse_length_table(summary)
    out += tisb_table(summary)
    out += hardware_table(summary)
    return out


def _n_eval(summary) -> str:
    ev = (summary.get("spawn") or {}).get("evaluation") or {}
    return str(ev.get("episodes", "?"))


def eval_set_text(summary) -> str:
    ev = (summary.get("spawn") or {}).get("evaluation")
    if not ev:
        return "the runs' reported evaluation episodes"
    share = "–" if ev.get("on_line_share") is None else f"{100 * ev['on_line_share']:.0f} %"
    return (f"the reported evaluation episodes ({ev['episodes']} from eval seed {ev['seed']}, {share} of them with the "
            "predator spawned on the start–goal line), raw unless the row says post-stratified")


def ceiling_text(mice: dict) -> str:
    c = mice.get("ceiling") or {}
    v = c.get("jaccard")
    shown = "undefined" if v is None or not math.isfinite(v) else f"{100 * v:.1f} %"
    return (f"ceiling: the mice overlap each other at {shown} (Jaccard, N = {c.get('n', '?')} vs {c.get('n', '?')} of "
            f"{mice['n_episodes']} mouse episodes)")


def spawn_tables(summary) -> list:
    sp = summary.get("spawn")
    if not sp:
        return []
    ar, ev, va = sp["arena"], sp["evaluation"], sp["validation"]
    pct = lambda v: "–" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    rows = [["the arena (fresh resets)", f"{ar['episodes']} (seed {ar['seed']})", pct(ar["on_line_share"]), ""],
            ["reported evaluation (every table)", f"{ev['episodes']} (eval seed {ev['seed']})",
             pct(ev["on_line_share"]),
             "every run and control played the same episodes" if ev.get("shared_by_every_run") else
             "the runs did not all play the same episodes"],
            ["validation (learning curves, old gate)", f"{va['episodes']} (seed {va['seed']})",
             pct(va["on_line_share"]),
             ""]]
    straight = summary["controls"].get("straight", {}).get("metrics", {})
    raw, post = straight.get("success", {}).get("mean"), straight.get("success_stratified", {}).get("mean")
    return [("Predator spawns: the arena and the evaluation sets",
             f"A spawn is on the line when its cell lies within the capture radius ({ar['capture_radius']}) of the "
             f"start–goal segment: {len(ar['on_line_cells'])} of the {ar['spawn_cells']} spawn cells. The arena's "
             f"distribution is stored with the study (`{SP.ARENA_FILE}`); 'post-stratified' success reweights each "
             "set's success on on-line and off-line spawns to the arena's shares. The straight runner: "
             f"{pct(raw)} raw on the reported episodes, {pct(post)} post-stratified.",
             ["episode set", "episodes", "on-line spawns", "note"], rows)]


def gate_tables(summary) -> list:
    word = {True: "passes", False: "fails", None: "undecided"}
    rows, mc = [], []
    for b, g in summary["gate"].items():
        pg = g.get("paired")
        undecided = ("fails: the old, looser gate fails (no per-episode outcomes for the paired one)"
                     if gate_rule(g) is False else "undecided (no per-episode outcomes)")
        new = ["–"] * 5 + [undecided] if not pg else [
            _fmt(pg["success"], "share"), _fmt(pg["straight"], "share"), _diff(pg["diff"], "share"),
            _diff(pg["lower"], "share"), _fmt(pg["median_steps"], "steps"), word[pg["passed"]]]
        old = f"{word[g['passed']]} ({_fmt(g['success'], 'share')} vs {_fmt(g.get('needed'), 'share')})"
        rows.append([b, *new, old,
                     word[g.get("passed_absolute", g["passed"])]])
        for r in (pg or {}).get("mcnemar", []):
            mc.append([b, str(r["seed"]), str(r["wins"]), str(r["losses"]), f"{r['p']:.4f}",
                       "loses" if r["p"] < ALPHA and r["losses"] > r["wins"] else
                       "wins" if r["p"] < ALPHA else "no difference at α = 0.05"])
    out = [("Competence gate of the baselines",
            f"The rule: the baseline is in the paper's regime when, over its seeds and the reported evaluation "
            f"episodes (the same episodes for the straight runner), the one-sided {100 * PAIRED_GATE['level']:.0f} % "
            f"lower bound of its success − the straight runner's (paired by episode, seeds averaged per episode) is "
            f"≥ −{100 * PAIRED_GATE['margin']:.0f} points and its median steps to the goal ≤ "
            f"{PAIRED_GATE['steps']:.0f} (docs/ANALYSIS.md §Statistics: why). A contrast with a baseline that fails it "
            "gets \"baseline not in the paper's regime\". Beside it, the old rules (not used for verdicts): the last "
            f"{GATE['evals']} validation evaluations ≥ min({GATE['success']:.2f}, straight there − "
            f"{GATE['margin']:.2f}), and the same at the fixed {GATE['success']:.2f}.",
            ["baseline", "success (reported episodes)", "straight runner, same episodes", "difference",
             "one-sided 95 % lower bound", "median steps to goal", "gate (the rule)", "old: anchored on validation",
             f"old: fixed {GATE['success']:.2f}"], rows)]
    for name, rows_ in (summary.get("vs_straight") or {}).items():
        if name in summary["gate"]:
            continue                                              # a baseline's rows are its gate's, above
        for r in rows_:
            mc.append([f"{name} (not a baseline)", str(r["seed"]), str(r["wins"]), str(r["losses"]), f"{r['p']:.4f}",
                       "loses" if r["p"] < ALPHA and r["losses"] > r["wins"] else
                       "wins" if r["p"] < ALPHA else "no difference at α = 0.05"])
    if mc:
        out.append(("Per seed against the straight runner (McNemar)",
                    "Episodes of the reported set that the seed's last checkpoint wins (success where the straight "
                    "runner is puffed) and loses (puffed where the straight runner succeeds); exact two-sided McNemar "
                    "p (binomial on the discordant episodes). The baselines' rows, then every other trained arm's "
                    "(whether dodging the predator is possible in this arena).",
                    ["condition", "seed", "wins", "losses", "exact McNemar p", "reading"], mc))
    return out


def competence_table(summary) -> list:
    rows = []
    for name, c in (summary.get("competence") or {}).items():
        if c is None:
            continue
        if "treatment" not in c:                     # the treatment arm has no runs (or its pilot is unfinished)
            rows.append([name, "–", "–", "–", "–", "–", c["state"]])
            continue
        ci = f"[{_diff(c['ci'][0], 'share')}, {_diff(c['ci'][1], 'share')}]" if c.get("ci") else "–"
        word = {True: "competent", False: NOT_COMPETENT, None: "undecided (one seed an arm)"}[c["competent"]]
        if c.get("state"):
            word = f"{word} ({c['state']})"
        rows.append([name, _fmt(c["treatment"], "share"), _fmt(c["baseline"], "share"), _diff(c["diff"], "share"),
                     ci, "paired over the shared episodes" if c["paired"] else "over seeds (Welch; no per-episode "
                     "outcomes)", word])
    if not rows:
        return []
    return [("Treatment competence",
             f"A verdict on waiting, episode length or overlap needs the treatment's goal rate (puffs allowed) within "
             f"{100 * COMPETENCE:.0f} points of the baseline's: the lower end of the 95 % interval of treatment − "
             "baseline ≥ −10 points (a stalling agent waits, takes long and may overlap; the never-moving control "
             "waits 100 %).",
             ["a − b", "goal rate a", "goal rate b", "difference", "95 % interval", "pairing", "verdict"], rows)]


def primary_table(summary) -> list:
    """The paper's claims (:data:`CLAIMS`), one primary test each, Holm-adjusted across the study's primary tests;
    a claim whose contrast has no runs yet says so (and why: its pilot, :func:`competences`)."""
    by = {(c["a"], c["b"], c["metric"]): c for c in summary["contrasts"] if c.get("primary")}
    conds, comp = summary["conditions"], summary.get("competence") or {}
    rows = []
    for (a, b), claims in CLAIMS.items():
        if [a, b] not in [list(x) for x in summary.get("contrast_pairs", [])]:
            continue
        for k, (_, effect, text) in claims.items():
            claim = next(n for n, m in PRIMARY.items() if m == k)
            unit = label_unit(summary, k)[1]
            c = by.get((a, b, k))
            if c is None:
                why = (comp.get(f"{a} − {b}") or {}).get("state") or (
                    f"no runs of {a} yet" if a not in conds else f"no runs of {b} yet" if b not in conds else
                    "not recomputable from the committed outputs" if k in summary.get("not_recomputed", {}) else
                    "not computed")
                if gate_rule(summary["gate"].get(b)) is False:
                    why = f"{why}; the baseline {b} fails the gate"
                if k in CEILING_CLAIMS and (u := _untestable(k, summary["mice"])):
                    why = f"{why}; and {u}"
                rows.append([claim, f"{a} − {b}", label_unit(summary, k)[0], text, "–", "–", "–", "–", why])
                continue
            pf = lambda v: f"{v:.3f}" if v is not None and math.isfinite(v) else "–"  # noqa: E731
            rows.append([claim, f"{a} − {b}", label_unit(summary, k)[0], text, _diff(c["diff"], unit),
                         pf(c["p_permutation"]) + ("" if c.get("p_exact") or not math.isfinite(c["p_permutation"])
                                                   else f" (MC, {c['p_relabellings']:,})"),
                         pf(c.get("p_holm")), str(c["n"][0]) + " / " + str(c["n"][1]), c.get("verdict", "")])
    if not rows:
        return []
    m = sum(1 for c in summary["contrasts"] if c.get("primary") and math.isfinite(c["p_permutation"]))
    return [("Primary tests: one per paper claim, Holm-adjusted",
             "Each of the paper's claims about VP-TD-MPC2 is tested by one primary metric; Holm's step-down correction "
             f"runs across the study's primary tests with a p ({m or 'none yet'} here), and the verdict reads the Holm p "
             "at α = 0.05 after the baseline's paired gate, the treatment's competence (waiting, length, overlap) and "
             "whether the mouse reference can test the claim (docs/ANALYSIS.md §Statistics). Every other contrast "
             "row below is descriptive.",
             ["claim", "contrast", "primary metric", "paper", "difference", "p (permutation)", "Holm p",
              "seeds (a / b)", "verdict"], rows)]


def contrast_tables(summary) -> list:
    c_rows = []
    for c in summary["contrasts"]:
        unit = label_unit(summary, c["metric"])[1]
        ci = f"[{_diff(c['ci'][0], unit)}, {_diff(c['ci'][1], unit)}]" if c["ci"] else "–"
        paper = "" if c.get("paper_effect") is None else f"{c['paper']} ({_diff(c['paper_effect'], unit)})"
        if c.get("paper") and c.get("paper_effect") is None:
            paper = c["paper"]
        excl = {None: "", True: "yes", False: "no"}[c["paper_excluded"]] if c.get("paper_effect") is not None else ""
        if excl and c.get("untestable"):
            excl = "untestable on this reference"
        if math.isfinite(c["p_permutation"]):
            p = f"{c['p_permutation']:.3f}" + ("" if c.get("p_exact") else f" (MC, {c['p_relabellings']:,})")
        else:
            p = "–"
        holm_p = f"{c['p_holm']:.3f}" if math.isfinite(c.get("p_holm", math.nan)) else ("–" if c["primary"] else "")
        nul = c.get("null")
        null_txt = "" if not nul else (f"{_diff(nul['diff'], unit)} [{_diff(nul['ci'][0], unit)}, "
                                       f"{_diff(nul['ci'][1], unit)}]" if nul["ci"] else _diff(nul["diff"], unit))
        outside = {None: "", True: "yes", False: "no"}[c.get("outside_null")]
        role = (f"primary: {c['claim']}" if c["primary"] else "null spread" if c["negative_control"]
                else "descriptive")
        name = f"{c['a']} − {c['b']}" + (" (negative control)" if c["negative_control"] else "")
        c_rows.append([name, label_unit(summary, c["metric"])[0], role, _diff(c["diff"], unit), ci, p, holm_p,
                       null_txt, outside, paper, excl, c.get("verdict", "")])
    ps = [c for c in summary["contrasts"] if math.isfinite(c["p_permutation"])]
    wording = "; ".join(sorted({p_wording(c["p_exact"], c["p_relabellings"]) for c in ps})) or (
        "none computed: every contrast has an arm with fewer than 2 seeds")
    out = primary_table(summary) + [("Contrasts (a − b over seeds)",
            "Difference of the seed means, its 95 % Welch t-interval and the two-sided permutation p over the seed "
            f"values (here: {wording}; 'MC': Monte-Carlo over that many random relabellings). One primary metric "
            "per paper claim (overlap up: Jaccard; waiting up: waiting; longer episodes: successful 5–50 length; "
            "fewer puffs: puffs per episode); Holm's correction across the study's primary tests, verdicts on "
            "those only (α = 0.05 on the Holm p); every other row is descriptive. The negative control (the "
            "baseline on other seeds minus the baseline) is the null spread beside each row: its difference and "
            "95 % interval, and whether the contrast lies outside it.",
            ["a − b", "metric", "role", "difference", "95 % interval", "p (permutation)", "Holm p", "null spread",
             "outside the null spread", "paper's effect", "paper's effect excluded", "verdict"], c_rows)]
    p_rows = []
    fmt_n = lambda n: "–" if n is None else (">1000" if n > 1000 else str(n))  # noqa: E731
    for r in summary["power"]:
        unit = label_unit(summary, r["metric"])[1]
        p_rows.append([f"{r['a']} − {r['b']}", label_unit(summary, r["metric"])[0], f"{r['n'][0]} / {r['n'][1]}",
                       _fmt(r["sd_pooled"], unit), _diff(r["observed"], unit), fmt_n(r["seeds_observed"]),
                       _diff(r["paper_effect"], unit) if r["paper_effect"] else "–", fmt_n(r["seeds_paper"])])
    out.append(("Power: seeds per arm needed",
                "For 80 % power of a two-sided t-test at α = 0.05 with the pooled between-seed standard deviation; "
                f"only contrasts with at least {MIN_POWER_SEEDS} seeds in each arm (below that the spread is not "
                "estimated); at least 4 per arm, the fewest at which an exact permutation test can reach p < 0.05."
                + ("" if p_rows else " **No contrast has enough seeds yet.**"),
                ["contrast", "metric", "seeds (a / b)", "pooled between-seed sd", "observed effect", "seeds for it",
                 "paper's effect", "seeds for it"], p_rows))
    return out


def mouse_length_table(summary) -> list:
    ml = summary["mice"].get("lengths")
    if not ml:
        return []
    rows = [["steps of 0.25 s to the goal", _fmt(ml["steps"], "steps"), _fmt(ml["paper"], "steps")],
            ["seconds to the goal", _fmt(ml["seconds"], "steps"), _fmt(ml["paper"], "steps")],
            [f"steps without waiting (displacement ≥ {ml['still_step']} per step)", _fmt(ml["moving_steps"], "steps"),
             _fmt(ml["paper"], "steps")]]
    return [("Mouse episode length, three readings",
             f"The shipped mice's goal-reaching episodes (mean; {ml['in_filter']} of {len(ml['per_episode_steps'])} "
             "pass the paper's 5–50-step filter). The paper's mice take 14.04 with no unit stated: 14.04 s matches "
             "these mice's seconds, 14.04 steps of 0.25 s (3.5 s) matches no shipped mouse, unless the waiting "
             "periods are left out; so the paper's figure is ambiguous and stands beside each reading.",
             ["reading", f"mice, {summary['mice']['n_episodes']} shipped episode(s)", "paper's mice (14.04)"], rows)]


def tisb_table(summary) -> list:
    rows = []
    for name, c in summary["conditions"].items():
        for seed, t in sorted((c.get("tisb_share") or {}).items(), key=lambda x: int(x[0])):
            rows.append([name, seed, "0.50", f"{t['mean']:.2f}", f"{t['at_50k']:.2f}", f"{t['end']:.2f}",
                         "never" if t["first_below_half"] is None else f"{t['first_below_half']:,}"])
    if not rows:
        return []
    return [("TISB's achieved negative share over training",
             "The paper's TISB samples 50 % negative windows (with a puff); the authors' pool sampler is faithful, so "
             "once puffs become rare the pool has too few negatives and the achieved share falls below 0.50 "
             "(`train.csv`, column `negative_share`: the last batch before each log row).",
             ["condition", "seed", "paper's share", "mean over training", "at 50k env steps", "last 10 % of training",
              "first step below 0.50"], rows)]


def hardware_table(summary) -> list:
    """Hardware per run, grouped by condition; a warning when the recorded kinds differ between arms, and a note
    when some runs predate the record (:func:`hardware_of`: "not recorded ...")."""
    rows, recorded, unrecorded, noted = [], {}, [], set()
    for name, c in summary["conditions"].items():
        by: dict[str, list[int]] = {}
        for seed, k in (c.get("hardware") or {}).items():
            by.setdefault(k, []).append(int(seed))
            if k.startswith("not recorded"):
                unrecorded.append(f"{name} seed {seed}")
                if k != "not recorded":    # the machine a note names: without its source and its details
                    noted.add(re.sub(r"\s*\(.*?\)", "", k.split(": ", 2)[-1]))
            else:
                recorded.setdefault(k, set()).add(name)
        for k, seeds in by.items():
            rows.append([name, ", ".join(map(str, sorted(seeds))), k])
    if not rows:
        return []
    note = "The machine each run trained on (`summary.json` key `hardware`)."
    if len(recorded) > 1:
        note += (" **Warning: the arms trained on different kinds of hardware** (the same seed can end far apart on "
                 "two CPU models, docs/TRAINING.md): compare arms within one kind where it matters.")
    if unrecorded:
        note += (f" {len(unrecorded)} run(s) predate the record ({', '.join(unrecorded)}): their hardware is not "
                 "in summary.json" + ("; where a note stands, it is what the commit notes say, not a measurement"
                                      if noted else "") + (", so whether every arm trained on one kind is not "
                                                           "established" if recorded else "") + ".")
    if len(noted) > 1:
        note += (" **Warning: by their commit notes these runs trained on different machines** (the same seed can "
                 "end far apart on two CPU models, docs/TRAINING.md).")
    return [("Hardware per run", note, ["condition", "seeds", "hardware"], rows)]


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
    from modules.hardware import cpu

    return cpu()[0]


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
    committed-run store (:mod:`study.run_store`), read for the runs the sweep directory lacks (a fresh clone has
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
        entry = {"last": {}, "best": {}, "evals": [], "steps": [], "runs": [done[s].name for s in sorted(done)],
                 "hardware": {}, "tisb_share": {}}
        for s, run in sorted(done.items()):
            for ck, fname in (("last", "rollouts.traj.pt"), ("best", "rollouts_best.traj.pt")):
                if (run / fname).exists():
                    tr = Trajectories.load(run / fname)
                    tr.meta["seed"] = s
                    entry[ck][s] = tr
            entry["evals"].append(_read_eval(run))
            note = (study.get("hardware_not_recorded") or {}).get(name)
            entry["hardware"][str(s)] = hardware_of(run, note.get(s) if isinstance(note, dict) else note)
            if (share := tisb_share(run)) is not None:
                entry["tisb_share"][str(s)] = share
            entry["steps"].append(int(json.loads((run / "summary.json").read_text())["step"]))
            timing.append({"condition": name, "seed": s, **run_timing(run, entry["evals"][-1]), "run": run.name})
        loaded[name] = entry
    controls = control_rollouts(*eval_cfgs, study["seeds"]) if loaded and eval_cfgs else {}
    arena = SP.load_or_measure(out_dir / SP.ARENA_FILE, eval_cfgs[0], world) if loaded and eval_cfgs else None
    sizes = [len(t) for e in loaded.values() for t in e["last"].values()] + \
            [len(t) for c in controls.values() for t in c.values()]
    matched_n = min([len(mice), *sizes])
    summary = _new_summary(study, preset, matched_n, mice, mice_desc, mice_ref, world)
    for name, e in loaded.items():
        seeds = sorted(e["last"])
        cond = {"seeds": seeds, "env_steps": int(min(e["steps"])), "runs": e["runs"], "overrides": conditions[name],
                "metrics": summarize(per_seed_values(e["last"], mice_ref, world, matched_n, arena)),
                "episodes": outcomes_of(e["last"], world), "hardware": e["hardware"]}
        if e["tisb_share"]:
            cond["tisb_share"] = e["tisb_share"]
        if len(e["best"]) == len(e["last"]):
            cond["metrics_best"] = summarize(per_seed_values(e["best"], mice_ref, world, matched_n, arena))
        summary["conditions"][name] = cond
        summary["curves"][name] = {
            k: iqm_curve([{int(r["step"]): r[k] for r in rows if k in r} for rows in e["evals"]])
            for k in ("success", "goal_rate", "return", "puffs")}
    for name, by_seed in controls.items():
        summary["controls"][name] = {"description": CONTROLS[name], "seeds": sorted(by_seed),
                                     "metrics": summarize(per_seed_values(by_seed, mice_ref, world, matched_n, arena)),
                                     "episodes": outcomes_of(by_seed, world)}
    baselines = dict.fromkeys([b for _, b in study.get("contrasts", [])]
                              + list(study.get("negative_control") or [])[1:])
    straight, validation = straight_on_validation(*eval_cfgs, world=world) if loaded and eval_cfgs else (None, None)
    summary["gate"] = {b: gate_from_evals(loaded[b]["evals"], straight)
                       | {"paired": paired_gate(summary["conditions"][b]["episodes"],
                                                summary["controls"].get("straight", {}).get("episodes"))}
                       for b in baselines if b in loaded}
    summary["spawn"] = spawn_summary(arena, summary, eval_cfgs, validation) if arena else None
    summary["vs_straight"] = vs_straight(summary["conditions"], summary["controls"].get("straight", {}).get("episodes"))
    summary["competence"] = competences(study, summary["conditions"])
    summary["contrast_pairs"] = [list(x) for x in study.get("contrasts", [])]
    summary |= analyse(study, summary["conditions"], summary["controls"], summary["mice"], summary["gate"],
                       summary["competence"])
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


def mouse_lengths(mice: Trajectories) -> dict:
    """The mice's episode length three ways, each to set beside the paper's 14.04 (whose unit is not stated): in
    0.25-s steps, in seconds, and in steps without the waiting periods (:func:`analysis.metrics.moving_steps_to_goal`);
    mean over the goal-reaching episodes, and how many pass the paper's 5–50 filter in steps."""
    steps = M.episode_length(mice)
    moving = M.moving_steps_to_goal(mice)
    dt = float(mice.meta.get("dt_s") or 0.25)
    mean = lambda v: float(torch.nanmean(v)) if torch.isfinite(v).any() else math.nan  # noqa: E731
    lo, hi = M.LENGTH_FILTER
    return {"steps": mean(steps), "seconds": mean(steps) * dt, "moving_steps": mean(moving), "dt_s": dt,
            "still_step": M.STILL_STEP, "per_episode_steps": [float(x) for x in steps.tolist()],
            "in_filter": int(((steps >= lo) & (steps <= hi)).sum()), "paper": PAPER_MICE["episode_length_success"]}


def _new_summary(study, preset, matched_n, mice, mice_desc, mice_ref, world) -> dict:
    mice_values = M.population_metrics(mice, mice_ref, world, matched_n)
    return {"study": study["name"], "title": study.get("title", study["name"]), "preset": preset, "unit": "seed",
            "interval": "95 % t-interval over seeds (none for one sample)", "checkpoint": "last",
            "matched_n": matched_n, "metrics": study_metrics(),
            "conditions": OrderedDict(), "controls": OrderedDict(),
            "mice": {"description": mice_desc, "n_episodes": len(mice), "warning": mouse_warning(len(mice)),
                     "metrics": {k: {"mean": v, "ci": None, "n": 1, "sd": math.nan} for k, v in mice_values.items()},
                     "ceiling": {"n": min(matched_n, len(mice) // 2),
                                 "jaccard": M.self_overlap(mice_ref["cells"], matched_n)},
                     "lengths": mouse_lengths(mice)},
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
    "overlap_mice_cells": "as overlap_jaccard", "overlap_agent_cells": "as overlap_jaccard",
    "episode_length_success": "as episode_length", "space_explored_pooled_all": "as space_explored",
    "success_stratified": "needs each episode's outcome and predator spawn"}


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
    arena = SP.load_or_measure(out_dir / SP.ARENA_FILE, env_cfg, world)
    for name, by_seed in controls.items():
        values = per_seed_values(by_seed, mice_ref, world, matched_n, arena)
        values["space_explored_pooled_30"] = [M.space_explored(M.visit_counts(by_seed[s], world))
                                              for s in sorted(by_seed)]
        summary["controls"][name] = {"description": CONTROLS[name], "seeds": sorted(by_seed),
                                     "metrics": summarize(values), "episodes": outcomes_of(by_seed, world)}
    summary["curves"] = old_summary.get("curves", {})
    straight, validation = straight_on_validation(env_cfg, eval_cfg, world)
    for b in dict.fromkeys(b for _, b in study.get("contrasts", [])):   # in the study's order
        curve = summary["curves"].get(b, {}).get("success")
        if curve:   # the mean over seeds per evaluation (the committed IQM of 3 seeds is their mean)
            summary["gate"][b] = competence_gate(curve["iqm"], None, straight) | {
                "steps_column": "not recorded in the committed curves", "eval_steps": curve["step"][-GATE["evals"]:],
                "paired": None}
    summary["spawn"] = spawn_summary(arena, summary, eval_cfgs, validation)
    summary["competence"] = competences(study, summary["conditions"])
    summary["contrast_pairs"] = [list(x) for x in study.get("contrasts", [])]
    summary |= analyse(study, summary["conditions"], summary["controls"], summary["mice"], summary["gate"],
                       summary["competence"])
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
             "Written by `python -m study.reproduce` (statistics: `analysis.study`; seed = unit; definitions: "
             "docs/ANALYSIS.md).", "",
             "```bash", command or f"python -m study.reproduce {study['name']}", "```", "",
             f"* preset: `{summary['preset']}`; seeds {study['seeds']}; commit of the training code: "
             f"`{summary.get('runs_commit') or _git_commit(root)}`; of this report: `{_git_commit(root)}`",
             f"* machine (this report): {_cpu_name()}, {os.cpu_count()} cores, {platform.system()} "
             f"{platform.release()}, torch {torch.__version__}"]
    timing = summary.get("timing") or []
    if timing:
        lines.append(timing_line(timing))
    if wall_s is not None:
        lines.append(f"* wall-clock of the launch that wrote this report: {wall_s / 60:.1f} min")
    lines += summary.get("training_lines", [])
    if load_log is not None or (timing and not summary.get("remade_from")):
        lines.append(f"* CPU load: {_load_stats(load_log)}")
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


def timing_line(timing: list[dict]) -> str:
    """The README's wall-clock line of the runs' :func:`run_timing` records."""
    tr, tot = [t["train_s"] for t in timing], [t["total_s"] for t in timing]
    return (f"* wall-clock per run: training {np.mean(tr) / 60:.1f} min on average (max {np.max(tr) / 60:.1f}), "
            f"{np.mean(tot) / 60:.1f} min with evaluations (max {np.max(tot) / 60:.1f}); {len(timing)} runs")


def _load_stats(load_log) -> str:
    """``load_log``: a file, or a list of files (e.g. one per sitting), of 'unix-time load1 ...' lines, recorded
    while the runs trained (the launch's own, or the sittings' logs given with ``--load-log``): all its samples
    (the runs record no clock times to cut it with, and their files' times are a checkout's)."""
    paths = [] if load_log is None else [load_log] if isinstance(load_log, (str, pathlib.Path)) else list(load_log)
    paths = [pathlib.Path(p) for p in paths if pathlib.Path(p).exists()]
    if not paths:
        return f"1-min load average when this report was written: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    samples = sorted((float(parts[0]), float(parts[1])) for path in paths for line in
                     path.read_text().splitlines() if len(parts := line.split()) >= 2)
    when = "while the runs trained"
    if not samples:
        return "no load samples in the load log"
    times, vals = [t for t, _ in samples], [v for _, v in samples]
    every = f" every {np.median(np.diff(times)):.0f} s" if len(times) > 1 else ""
    return (f"1-min load average sampled{every} {when}: mean {np.mean(vals):.2f}, "
            f"max {np.max(vals):.2f} on {os.cpu_count()} cores ({len(vals)} samples)")
