"""The learning curve of training runs: success, goal rate, puffs and return of every validation pass
(``eval.csv``) over env steps, one line per run with a marker per pass, and where a run has finished its reported
evaluation (``summary.json``: the last agent, the best checkpoint) as separate markers at the step they come from.

Every training run writes its own (``learning_curve.png`` in the run directory: redrawn after a validation pass
at most every few minutes, and at the end or on a stop); ``analysis.analyze`` draws one for every run directory found in its inputs (``figures/learning_curves.png``).
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
from collections.abc import Mapping

#: (eval.csv column, panel title)
PANELS = (("success", "success (goal, no puff)"), ("goal_rate", "goal rate"), ("puffs", "puffs per episode"),
          ("return", "return"))
#: one per run, cycled (a colour distinction doubled by line style and marker, as in analysis.figures)
LINESTYLES = ["-", "--", "-.", ":"]
MARKERS = ["o", "s", "^", "D", "v", "P"]


def read_curve(run_dir) -> dict[str, list[float]]:
    """``eval.csv`` of ``run_dir`` as columns (``step`` and the :data:`PANELS` keys), rows in step order; empty
    lists where the run has no validation pass yet."""
    path = pathlib.Path(run_dir) / "eval.csv"
    rows = []
    if path.is_file():
        with path.open() as f:
            rows = sorted(csv.DictReader(f), key=lambda r: float(r["step"]))
    cols = ["step", *(k for k, _ in PANELS)]
    return {k: [float(r[k]) if r.get(k) not in (None, "") else math.nan for r in rows] for k in cols}


def _reported(run_dir) -> dict[str, tuple[float, dict[str, float]]]:
    """The finished run's reported evaluations: {"last": (step, values), "best": (step, values)}."""
    path = pathlib.Path(run_dir) / "summary.json"
    try:
        s = json.loads(path.read_text()) if path.is_file() else {}
    except ValueError:
        return {}
    if not s.get("finished"):
        return {}
    out = {}
    for which, prefix, step in (("last", "eval_", s.get("eval_step", s.get("step"))),
                                ("best", "best_", s.get("best_step"))):
        values = {k: float(s[prefix + k]) for k, _ in PANELS if isinstance(s.get(prefix + k), (int, float))}
        if values and step is not None:
            out[which] = (float(step), values)
    return out


def learning_curve_figure(runs: Mapping[str, str | pathlib.Path], path) -> pathlib.Path | None:
    """Draw ``runs`` (label → run directory) into ``path`` (PNG); None, nothing written, when no run has a
    validation pass yet."""
    curves = {label: (read_curve(d), _reported(d)) for label, d in runs.items()}
    curves = {k: v for k, v in curves.items() if v[0]["step"]}
    if not curves:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(3.3 * len(PANELS), 3.0))
    for i, (label, (curve, reported)) in enumerate(curves.items()):
        style = dict(ls=LINESTYLES[i % len(LINESTYLES)], marker=MARKERS[i % len(MARKERS)], ms=3, lw=1.2)
        for ax, (key, _) in zip(axes, PANELS):
            line, = ax.plot(curve["step"], curve[key], label=label if ax is axes[0] else None, **style)
            for which, marker in (("last", "*"), ("best", "X")):
                if which in reported and key in reported[which][1]:
                    ax.plot([reported[which][0]], [reported[which][1][key]], marker, ms=9, color=line.get_color(),
                            mec="k", mew=0.5, label=f"{label}: reported, {which}" if ax is axes[0] else None)
    for ax, (key, title) in zip(axes, PANELS):
        ax.set_title(title)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        if key in ("success", "goal_rate"):
            ax.set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=6, loc="best")
    fig.suptitle("validation passes (lines); reported evaluation of the last agent (*) and best checkpoint (X)",
                 fontsize=8)
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run_dirs_under(inputs) -> list[pathlib.Path]:
    """The training run directories (holding ``eval.csv``) named in or found under ``inputs``, sorted."""
    found = set()
    for p in map(pathlib.Path, inputs):
        if p.is_dir():
            found |= {f.parent for f in p.rglob("eval.csv")}
        elif p.is_file() and (p.parent / "eval.csv").is_file():
            found.add(p.parent)
    return sorted(found)
