"""The pilot report: does a preset's plain baseline reach the paper's regime before a study spends its budget?

A study such as ``paper_regime`` asks that plain TD-MPC2 pass the competence gate
(:func:`analysis.statistics.competence_gate`: over the last 3 evaluations, success without a puff ≥ min(0.70, the
straight runner's success on the same validation episodes − 0.10) and median steps to the goal ≤ 10) in most seeds
of a pilot before its runs are spent on a preset. This module turns the pilot's committed run directories into that
answer:

    python -m study.pilot results/paper_regime/pilot/runs/tdmpc2_seed*

prints markdown: per run its learning curve (``eval.csv``: the validation passes, or for runs trained before the
evaluation schedule, the 100-episode evaluations), its reported evaluation of the last and the best checkpoint
(``summary.json``) and its own gate; then how many finished runs pass, and the gate on the seed mean (as a study's
report computes it). Runs that did not finish are shown but never counted. The gate's anchor, the straight runner
on the runs' validation episodes, runs on the env and eval settings composed from ``conf/`` with the first run's
stored overrides (read as data). With ``--controls`` it adds the straight-to-goal runner and the never-moving agent
on the same validation and reported episodes: the plain baseline of the paper is a direct runner, and the straight
runner's success on these episodes is what running straight earns.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib

from analysis.statistics import GATE
from analysis.study import _read_eval, finished, gate_from_evals

#: (eval.csv column, header, format)
COLUMNS = (("success", "success (no puff)", "{:.2f}"), ("goal_rate", "goal rate", "{:.2f}"),
           ("puffs", "puffs / episode", "{:.2f}"), ("median_steps_to_goal", "median steps to goal", "{:.1f}"),
           ("episodes", "episodes", "{:.0f}"))


def _fmt(v, form: str) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else form.format(v)


def run_report(run: pathlib.Path, straight: float | None = None) -> tuple[list[str], list[dict], dict | None]:
    """Markdown lines for one run directory, its eval.csv rows and its gate (None when it did not finish);
    ``straight``: the gate's anchor (:func:`analysis.statistics.gate_threshold`)."""
    rows = _read_eval(run) if (run / "eval.csv").exists() else []
    done = finished(run)
    last = f"{int(rows[-1]['step']):,}" if rows else "0"
    out = [f"**{run.name}** ({'finished' if done else f'not finished: last evaluation at {last} env steps'}):", "",
           "| env steps | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
           "|---:|" + "---:|" * len(COLUMNS)]
    out += [f"| {int(r['step']):,} | " + " | ".join(_fmt(r.get(k), f) for k, _, f in COLUMNS) + " |" for r in rows]
    gate = gate_from_evals([rows], straight) if done and rows else None
    if done:
        s = json.loads((run / "summary.json").read_text())
        for which, pre in (("last", "eval_"), ("best", "best_")):
            if f"{pre}success" in s:
                at = f" (from {int(s['best_step']):,} env steps)" if which == "best" and "best_step" in s else ""
                line = (f"Reported evaluation, {which} checkpoint{at}: success {s[pre + 'success']:.2f}, goal rate "
                        f"{s[pre + 'goal_rate']:.2f}, puffs / episode {s[pre + 'puffs']:.2f}, median steps to goal "
                        f"{_fmt(s.get(pre + 'median_steps_to_goal'), '{:.1f}')}")
                out += ["", line]
        cpu = (f"; CPU: {s['train_cpu_s']:,.0f} s training, {s['eval_cpu_s']:,.0f} s evaluation"
               if "train_cpu_s" in s else "")
        out += [f"Wall-clock: {s['wall_s']:,.0f} s{cpu}"]
    if gate is not None:
        out += ["", _gate_line(gate)]
    return out + [""], rows, gate


def _gate_line(g: dict) -> str:
    verdict = {True: "passed", False: "not passed", None: "undecided"}[g["passed"]]
    anchor = "" if g["straight"] is None else f"; straight runner {g['straight']:.2f}"
    absolute = {True: "passed", False: "not passed", None: "undecided"}[g["passed_absolute"]]
    return (f"Competence gate (last {g['evals']} evaluations, at {', '.join(f'{s:,}' for s in g['eval_steps'])}): "
            f"success {g['success']:.2f} (≥ {g['needed']:.2f} needed{anchor}), median steps to the goal "
            f"{g['median_steps']:.1f} (≤ {GATE['steps']}): **{verdict}** (at the fixed {GATE['success']:.2f}: "
            f"{absolute})")


def report(runs: list[pathlib.Path], straight: float | None = None) -> str:
    """The whole pilot report (module docstring); ``straight``: the gate's anchor (None: the fixed 0.70)."""
    lines, gates, rows = [], [], []
    for run in runs:
        part, evals, gate = run_report(run, straight)
        lines += part
        if gate is not None:
            gates.append(gate)
            rows.append(evals)
    n_pass = sum(g["passed"] is True for g in gates)
    lines.append(f"**Gate per seed: {n_pass} of {len(gates)} finished runs pass** "
                 f"({len(runs) - len(gates)} not finished, not counted).")
    if rows:
        lines += ["", "Seed mean (as a study's report computes it): " + _gate_line(gate_from_evals(rows, straight))]
    return "\n".join(lines) + "\n"


def gate_anchor(run: pathlib.Path) -> float | None:
    """The straight runner's success on ``run``'s validation episodes (None without stored overrides: the gate
    then asks for the fixed 0.70)."""
    from analysis.stored import load_overrides
    from analysis.study import straight_on_validation

    from .reproduce import eval_setup

    f = run / ".hydra" / "overrides.yaml"
    return straight_on_validation(*eval_setup(load_overrides(f)))[0] if f.exists() else None


def controls_report(run: pathlib.Path, names=("straight", "still")) -> str:
    """The controls on ``run``'s validation and reported episodes (module docstring), as a markdown table."""
    from analysis.metrics import puff_count, reached_goal, success
    from analysis.stored import load_overrides
    from analysis.study import control_rollouts

    from .reproduce import eval_setup

    overrides = load_overrides(run / ".hydra" / "overrides.yaml")
    env, ev = eval_setup(overrides)
    out = [f"Controls on the same episodes (env and eval of `{' '.join(overrides)}`):",
           "", "| control | episodes | eval seed | success (no puff) | goal rate | puffs / episode | median steps |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for seed, n, which in ((ev["validation_seed"], ev["validation_episodes"], "validation"),
                           (ev["seed"], ev["episodes"], "reported")):
        trajs = control_rollouts(env, {**ev, "seed": seed, "episodes": n, "num_envs": n}, [0], names=names)
        for name in names:
            tr = next(iter(trajs[name].values()))
            out.append(f"| {name} | {n} ({which}) | {seed} | {success(tr).float().mean():.2f} | "
                       f"{reached_goal(tr).float().mean():.2f} | {puff_count(tr).float().mean():.2f} | "
                       f"{tr.length.float().median():.0f} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=pathlib.Path, help="run directories (eval.csv, summary.json)")
    p.add_argument("--controls", action="store_true",
                   help="also the straight runner and the never-moving agent on the same episodes")
    args = p.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / "eval.csv").exists() and not (r / "train.csv").exists()]
    if missing:
        p.error(f"not run directories (no eval.csv or train.csv): {', '.join(missing)}")
    print(report(args.runs, gate_anchor(args.runs[0])), end="")
    if args.controls:
        print("\n" + controls_report(args.runs[0]), end="")


if __name__ == "__main__":
    main()
