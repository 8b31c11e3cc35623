"""The comparison report: metrics of every condition (mean over its units with t-intervals) as JSON and CSV, all
figures (PNG + SVG) and one self-contained HTML page (figures embedded) that lays the conditions side by side in the
paper's order, with the paper's reported values next to ours where they exist.

    from analysis.report import write_report
    write_report({"mice": mice_traj, "straight": straight_traj}, "out/report")
"""
from __future__ import annotations

import base64
import csv
import datetime
import html
import json
import math
import pathlib
import re
from collections.abc import Mapping

import numpy as np
import torch

from cellworld.trajectory import Trajectories
from cellworld.world import World

from . import figures as F
from . import metrics as M
from .metric_table import METRIC_TABLE, with_role

#: the report's paper columns → the metric table's (:data:`analysis.metric_table.PAPER_COLUMNS`)
_TABLE_COLUMN = {"mice": "mice", "rl": "tdmpc2", "vp": "vp_tdmpc2"}
#: the paper's reported values (docs/PAPER.md §Reported numbers), each under the metric of the same definition
#: (:data:`analysis.metric_table.METRIC_TABLE`); columns: mice (the paper's published mice), RL / TD-MPC2,
#: VP-TD-MPC2
PAPER_VALUES = {k: {c: m.paper[t] for c, t in _TABLE_COLUMN.items() if t in m.paper}
                for k, m in METRIC_TABLE.items() if m.paper}
PAPER_COLUMNS = {"mice": "mice (published)", "rl": "TD-MPC2 / RL", "vp": "VP-TD-MPC2"}
PAPER_NOTES = ("Paper values: Han et al., “Of Mice and Machines”, ICML 2025 (docs/PAPER.md §Reported numbers in the "
               "micebench repository), each only beside the metric of its definition; the mice column's paper values "
               "are the paper's published mice (8 mice, about 1 000 trajectories), not these episodes. The paper's "
               "coverage overlap has no formula: our reading is the Jaccard of visited cells. Its episode length "
               "(mice 14.04) does not say whether it is in seconds or 0.25-s steps.")

#: (pattern, rank) checked in this order: specific names first; conditions matching none come after, by name
_ORDER = [(r"mouse|mice", 0), (r"vp", 2), (r"tisb|ptsd", 3), (r"smirl", 4), (r"(^|_)per($|_)", 5), (r"tdmpc", 1),
          (r"sac", 6), (r"dqn", 7), (r"ppo", 8), (r"dreamer", 9), (r"llm|gpt", 10), (r"iql", 11), (r"(^|_)bc($|_)", 12),
          (r"cql", 13), (r"still", 19), (r"random", 20), (r"straight", 21), (r"cautious", 22)]

#: how a unit is shown after a row's label (shares are shown in %, counts bare)
_SHOWN_UNIT = {"share": "%", "count": ""}


def rows() -> list[tuple[str, str, str, str]]:
    """The metric rows of the table, read from the one table when called (:mod:`analysis.metric_table`, role
    "report"): key, label, unit shown, format ("pct" share in %, "f1" / "f2" / "f3" decimals, "int", "xy")."""
    return [(k, METRIC_TABLE[k].label, _SHOWN_UNIT.get(METRIC_TABLE[k].unit, METRIC_TABLE[k].unit), METRIC_TABLE[k].fmt)
            for k in with_role("report")]


def shares() -> set[str]:
    """The report's rows of shares: their intervals are bounded to [0, 1]."""
    return {k for k, _, _, kind in rows() if kind == "pct"}


SECTIONS = ["Summary", "Metrics", "Visitation density", "Trajectories", "Episode length", "Before and after detection",
            "First three steps", "Definitions", "Inputs"]


def order_conditions(names, sources: Mapping[str, str] | None = None) -> list[str]:
    """Conditions in the paper's order: mice, TD-MPC2, VP-TD-MPC2, TISB, SMiRL, PER, model-free, LLM, offline,
    then scripted policies, then the rest by name."""
    sources = sources or {}

    def rank(n):
        low = n.lower()
        if sources.get(n) == "mouse":
            return (0, low)
        for pat, r in _ORDER:
            if re.search(pat, low):
                return (r, low)
        return (50, low)
    return sorted(names, key=rank)


def paper_column(name: str, source: str | None) -> str | None:
    """Which of the paper's columns (``mice``, ``rl``, ``vp``) a condition corresponds to, from its name."""
    low = name.lower()
    if source == "mouse" or re.search(r"mouse|mice", low):
        return "mice"
    if re.search(r"vp", low):
        return "vp"
    if re.search(r"tdmpc", low):
        return "rl"
    return None


def compute_metrics(conditions: Mapping[str, Trajectories], reference: str | None = "mice",
                    matched_n: int | None = None, seed: int = 0, progress: bool = False) -> dict:
    """All metrics of every condition: {condition: {metric: {"value", "low", "high", "ci_level", "per_unit"}}}
    plus ``"_meta"``. Each unit (seed for agents) is one population (:func:`analysis.metrics.population_metrics`);
    a condition's value is the mean over its units with a 95 % t-interval over them (none for one unit), the
    statistic of the study reports. The reference (the mice) is one population: its episodes pooled, no interval.
    ``reference`` names the condition the overlap metrics compare against (None or absent: no overlap rows);
    ``matched_n`` (episodes per side of the pooled and set measures) defaults to the smallest population."""
    from .statistics import t_interval

    names = list(conditions)
    worlds = {conditions[n].meta.get("world", "21_05") for n in names}
    if len(worlds) != 1:
        raise ValueError(f"all conditions must share one world, got {sorted(worlds)}")
    world = World.load(worlds.pop())
    ref = reference if reference in conditions else None
    pops = {}
    for n in names:
        tr, units = conditions[n], conditions[n].units()
        if n == ref:
            pops[n] = {"all": tr}
        else:
            pops[n] = {u: tr.select(torch.tensor([i for i, x in enumerate(units) if x == u]))
                       for u in dict.fromkeys(units)}
    matched = matched_n or min(len(t) for p in pops.values() for t in p.values())
    mice = M.reference(conditions[ref], world) if ref is not None else None
    result: dict = {}
    it = names
    if progress:
        from tqdm import tqdm
        it = tqdm(names, desc="metrics", unit="condition")
    bounded = shares()
    for ci, n in enumerate(it):
        per_unit: dict[str, list] = {}
        for j, tr in enumerate(pops[n].values()):
            for k, v in M.population_metrics(tr, mice if n != ref else None, world, matched, seed=seed + j).items():
                per_unit.setdefault(k, []).append(v)
        r: dict = {"n_episodes": _plain(len(conditions[n])), "n_units": _plain(len(set(conditions[n].units())))}
        for k, v in per_unit.items():
            if k == "n_episodes":
                continue
            t = t_interval(v, bounds=(0.0, 1.0) if k in bounded else (-math.inf, math.inf))
            r[k] = {"value": t["mean"], "low": t["ci"][0] if t["ci"] else None, "high": t["ci"][1] if t["ci"] else None,
                    "ci_level": "unit" if t["ci"] else None, "per_unit": v}
        fs = torch.nanmean(M.first_steps(conditions[n]), 0)
        r["first_steps_mean"] = _plain([[None if not math.isfinite(v) else v for v in p] for p in fs.tolist()])
        result[n] = r
    result["_meta"] = {"reference": ref, "matched_n": matched, "ci": 0.95, "world": world.name, "seed": seed,
                       "ci_note": "value: mean over units (seeds) of each unit's metric; interval: 95 % t-interval "
                                  "over the units (none for one unit, e.g. the pooled mouse reference)."}
    return result


def _plain(value) -> dict:
    return {"value": value, "low": None, "high": None, "ci_level": None}


# ---------------------------------------------------------------------------------------------- formatting
def _fmt(v, kind: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if kind == "int":
        return str(int(v))
    if kind == "pct":
        return f"{100 * v:.1f}"
    if kind == "xy":
        return "; ".join("—" if p[0] is None else f"({p[0]:.3f}, {p[1]:.3f})" for p in v)
    return f"{v:.{ {'f1': 1, 'f2': 2, 'f3': 3}.get(kind, 3)}f}"


def _cell(entry: dict | None, kind: str) -> str:
    if entry is None:
        return "—"
    s = _fmt(entry["value"], kind)
    if entry.get("low") is not None and kind not in ("int", "xy"):
        s += f" <span class='ci'>[{_fmt(entry['low'], kind)}, {_fmt(entry['high'], kind)}]"
        s += "</span>"
    return s


def _paper_fmt(v, kind) -> str:
    """A paper value as shown: a pair is the paper's range (13.89–14.25)."""
    if isinstance(v, (tuple, list)):
        return "–".join(_fmt(x, kind) for x in v)
    return _fmt(v, kind)


def write_csv(metrics: dict, path, order: list[str], columns: Mapping[str, str | None]) -> None:
    """One row per (condition, metric): value, CI bounds and level, both CIs, the paper's value."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["condition", "metric", "value", "low", "high", "n_units", "paper_value"])
        for n in order:
            for key, e in metrics[n].items():
                pv = PAPER_VALUES.get(key, {}).get(columns.get(n) or "", "")
                pv = "–".join(map(str, pv)) if isinstance(pv, (tuple, list)) else pv
                val = json.dumps(e["value"]) if isinstance(e["value"], list) else e["value"]
                w.writerow([n, key, val, e["low"], e["high"], len(e.get("per_unit") or [1]), pv])


def _img(path: pathlib.Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<figure><img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'/><figcaption>{html.escape(alt)}" \
           f" (<code>{html.escape(path.name)}</code>, SVG alongside)</figcaption></figure>"


#: the Definitions section: the common rules, each row's definition (the metric table's), the intervals
_COMMON = ("Prey centre at each step, t = 0 up to and including the first goal step (frozen tails dropped); cell = "
           "nearest free cell centre (295 in 21_05); a path's cells: those of its states and of 16 points on each "
           "step's segment. One step = 0.25 s for mice, the env's step for rollouts. Detection: t_d = first step with "
           "the predator visible, windows of 4 steps clipped to the episode, episodes without detection excluded.")
_INTERVALS = ("Each unit (seed) is one population; the value is the mean over units with a 95 % t-interval over them; "
              "one unit (and the pooled reference) shows no interval.")


def definitions() -> list[tuple[str, str]]:
    """(term, definition) of the report's Definitions section, each row's from the metric table."""
    return [("Common", _COMMON), *((label, METRIC_TABLE[key].definition) for key, label, _, _ in rows()),
            ("Intervals", _INTERVALS)]


def write_html(metrics: dict, figures: dict[str, list[pathlib.Path]], path, order: list[str],
               columns: Mapping[str, str | None], inputs: Mapping[str, str], title: str,
               learning_curves: pathlib.Path | None = None) -> None:
    meta = metrics["_meta"]
    css = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#111}table{border-collapse:collapse;"
           "font-size:13px}td,th{border:1px solid #999;padding:3px 6px;text-align:right;vertical-align:top}"
           "td:first-child,th:first-child{text-align:left}.ci{color:#555;font-size:11px}.paper{display:block;"
           "color:#000;font-style:italic;font-size:11px}img{max-width:100%}figure{margin:1em 0}"
           "figcaption{font-size:12px;color:#333}code{font-size:12px}")
    h = [(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{css}</style>"
          f"</head><body><h1>{html.escape(title)}</h1>")]
    h.append("<h2 id='summary'>Summary</h2><p>" + html.escape(
        f"{len(order)} conditions, side by side in the paper's order: " + ", ".join(
            f"{n} (N = {metrics[n]['n_episodes']['value']})" for n in order)
        + f". Overlap reference: {meta['reference'] or 'none'}. Space explored at matched N = {meta['matched_n']}. "
          f"World {meta['world']}. Generated "
          f"{datetime.datetime.now().isoformat(timespec='seconds')}.") + "</p>")
    h.append("<h2 id='metrics'>Metrics</h2><table><tr><th>metric</th>" + "".join(
        f"<th>{html.escape(n)}" + (f"<br><span class='ci'>paper: {PAPER_COLUMNS[columns[n]]}</span>"
                                   if columns.get(n) else "") + "</th>" for n in order) + "</tr>")
    for key, label, unit, kind in rows():
        if not any(key in metrics[n] for n in order):
            continue
        u = f" ({unit})" if unit else ""
        row = f"<tr><td>{html.escape(label + u)}</td>"
        for n in order:
            cell = _cell(metrics[n].get(key), kind)
            col = columns.get(n)
            pv = PAPER_VALUES.get(key, {}).get(col) if col else None
            if pv is not None:
                cell += f"<span class='paper'>paper: {html.escape(_paper_fmt(pv, kind))}</span>"
            row += f"<td>{cell}</td>"
        h.append(row + "</tr>")
    h.append("</table><p class='ci'>" + html.escape(PAPER_NOTES + " Shares in %. " + meta["ci_note"]) + "</p>")
    captions = {"density": ("Visitation density", "Per-cell visitation density on the hex grid (obstacles hatched)"),
                "trajectories": ("Trajectories", "Prey paths: wall-following solid blue, others dashed red"),
                "episode_length": ("Episode length", "Episode-length histograms (goal-reaching episodes)"),
                "detection": ("Before and after detection", "Goal-distance change around the first detection"),
                "first_steps": ("First three steps", "Positions of steps 1–3 with their means (stars)")}
    for key, (section, cap) in captions.items():
        h.append(f"<h2 id='{key}'>{section}</h2>")
        png = [p for p in figures.get(key, []) if p.suffix == ".png"]
        h.append(_img(png[0], cap) if png else "<p>(no figure)</p>")
    if learning_curves is not None:
        h.append("<h2 id='learning_curves'>Learning curves</h2>")
        h.append(_img(pathlib.Path(learning_curves), "Validation passes of every training run found in the inputs "
                                                     "(eval.csv) and their reported evaluations (summary.json)"))
    h.append("<h2 id='definitions'>Definitions</h2><dl>" + "".join(
        f"<dt><b>{html.escape(a)}</b></dt><dd>{html.escape(b)}</dd>" for a, b in definitions()) + "</dl>")
    h.append("<h2 id='inputs'>Inputs</h2><ul>" + "".join(
        f"<li><b>{html.escape(n)}</b>: {html.escape(inputs.get(n, ''))}</li>" for n in order) + "</ul>")
    h.append("</body></html>")
    pathlib.Path(path).write_text("\n".join(h), encoding="utf-8")


def make_figures(conditions: Mapping[str, Trajectories], order: list[str], fig_dir) -> dict[str, list[pathlib.Path]]:
    """All report figures for the conditions in ``order`` into ``fig_dir``."""
    fig_dir = pathlib.Path(fig_dir)
    world = World.load(conditions[order[0]].meta.get("world", "21_05"))
    counts = {n: M.visit_counts(conditions[n], world) for n in order}
    out = {"density": F.density_figure({n: M.occupancy(counts[n]) for n in order}, world, fig_dir / "density")}
    paths, wall = {}, {}
    for n in order:
        tr = conditions[n]
        m, xy = M.analysed_mask(tr), M.positions(tr)
        paths[n] = [xy[e][m[e]].numpy() for e in range(len(tr))]
        wall[n] = M.wall_following(tr).tolist()
    out["trajectories"] = F.trajectory_figure(paths, wall, world, fig_dir / "trajectories")
    out["episode_length"] = F.length_histograms({n: M.episode_length(conditions[n]).numpy() for n in order},
                                                fig_dir / "episode_length",
                                                dt_s={n: conditions[n].dt_s for n in order})
    out["detection"] = F.detection_figure({n: M.detection_curve(conditions[n]).numpy() for n in order},
                                          fig_dir / "detection")
    out["first_steps"] = F.first_steps_figure({n: M.first_steps(conditions[n]).numpy() for n in order}, world,
                                              fig_dir / "first_steps")
    return out


def write_report(conditions: Mapping[str, Trajectories], out_dir, reference: str | None = "mice",
                 seed: int = 0, order: list[str] | None = None,
                 paper_columns: Mapping[str, str | None] | None = None, inputs: Mapping[str, str] | None = None,
                 title: str = "micebench behaviour report", progress: bool = False,
                 learning_curves: pathlib.Path | None = None) -> dict:
    """Write ``metrics.json``, ``metrics.csv``, ``figures/*.png|svg`` and ``report.html`` into ``out_dir``.

    Args:
        conditions: condition name → trajectories (one world).
        reference: condition the overlap metrics compare against (the mice).
        order: display order (default :func:`order_conditions`).
        paper_columns: condition → ``"mice"`` | ``"rl"`` | ``"vp"`` | None: which of the paper's values to show
            next to it (default :func:`paper_column` by name/source).
        inputs: condition → a description of where its data came from (shown in the report).
        learning_curves: a learning-curve figure (:mod:`analysis.learning_curve`) to show, or None.
    Returns: {"metrics": ..., "paths": {...}}.
    """
    if not conditions:
        raise ValueError("write_report needs at least one condition")
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sources = {n: t.meta.get("source") for n, t in conditions.items()}
    order = order or order_conditions(list(conditions), sources)
    columns = dict(paper_columns) if paper_columns is not None else {n: paper_column(n, sources[n]) for n in order}
    metrics = compute_metrics({n: conditions[n] for n in order}, reference, seed=seed, progress=progress)
    figs = make_figures(conditions, order, out_dir / "figures")
    metrics["_meta"]["order"] = order
    metrics["_meta"]["paper_columns"] = columns
    metrics["_meta"]["paper_values"] = PAPER_VALUES
    metrics["_meta"]["inputs"] = dict(inputs or {})
    (out_dir / "metrics.json").write_text(json.dumps(_nan_to_none(metrics), indent=2))
    write_csv(metrics, out_dir / "metrics.csv", order, columns)
    write_html(metrics, figs, out_dir / "report.html", order, columns, dict(inputs or {}), title, learning_curves)
    return {"metrics": metrics, "paths": {"html": out_dir / "report.html", "json": out_dir / "metrics.json",
                                          "csv": out_dir / "metrics.csv", "figures": figs}}


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (np.floating, np.integer)):
        return _nan_to_none(x.item())
    return x
