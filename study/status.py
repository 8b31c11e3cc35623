"""Where a study stands (``python -m study.reproduce <study> --status``): every run stored, in progress or not
started, and the CPU time left, read from files only (no run is started, nothing is written; seconds on a fresh
clone).

A run is

* **stored** when its committed copy (``results/<study>/runs/<run id>/``) or its sweep directory says it finished
  (``summary.json`` ``finished``); its CPU time is the summary's ``train_cpu_s + eval_cpu_s``;
* **in progress** when its run directory exists in the sweep directory without a finished summary: its step is the
  last ``train.csv`` row's, the newest checkpoint's step and hardware are its counters' (``step``,
  ``hardware_segments``; else the ``hardware:`` lines of ``train.log``), and the CPU time left is
  (``total_steps`` − step) × the checkpoint's measured rate (``train_cpu_s`` / its ``step``); without a checkpoint
  the rate is the wall-clock one of ``train.csv`` (``wall_s`` / ``step``, marked "wall");
* **in progress (packed)** when an in-flight pack of it lies in ``results/<study>/inflight/<run id>/`` (written by
  ``--pack-inflight``) and the sweep directory does not hold it;
* **not started** otherwise: its CPU time is projected as the mean of the stored runs of its condition, else of
  every stored run of the study (marked "~": a variance-penalised arm costs more than a plain one).
"""
from __future__ import annotations

import csv
import json
import math
import pathlib
import re

import torch
import yaml

STORED, RUNNING, PACKED, NOT_STARTED = "stored", "in progress", "in progress (packed)", "not started"


def _summary(run: pathlib.Path) -> dict:
    try:
        return json.loads((run / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def _last_csv_row(path: pathlib.Path) -> dict | None:
    """The last complete row of a CSV file (a row being written is skipped)."""
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return None
    for row in reversed(rows):
        try:
            return {k: float(v) for k, v in row.items() if k in ("step", "wall_s") and v not in (None, "")}
        except ValueError:
            continue
    return None


def _total_steps(run: pathlib.Path) -> int | None:
    try:
        cfg = yaml.safe_load((run / ".hydra" / "config.yaml").read_text())
        return int(cfg["total_steps"])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return None


def _checkpoint_counters(run: pathlib.Path) -> tuple[pathlib.Path | None, dict | None]:
    """The newest checkpoint file (``checkpoint*.pt``) of a run and its counters (memory-mapped: the model and the
    buffer are not read); (None, None) without a readable one."""
    for path in sorted(run.glob("checkpoint*.pt"), key=lambda p: p.stat().st_mtime, reverse=True):
        try:
            state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
            counters = state.get("counters") if isinstance(state, dict) else None
        except Exception:  # noqa: BLE001: a checkpoint half-written by another process, or corrupt: try the next
            continue
        if isinstance(counters, dict):
            return path, counters
    return None, None


def _log_hardware(run: pathlib.Path) -> list[str]:
    try:
        text = (run / "train.log").read_text(errors="replace")
    except OSError:
        return []
    return list(dict.fromkeys(m.group(1).strip() for m in re.finditer(r"^hardware: (.+)$", text, re.M)))


def _hardware(counters: dict | None, run: pathlib.Path) -> str:
    """The hardware of each process that trained the run (``hardware_segments`` of a checkpoint's counters or a
    summary), else of a summary's ``hardware``, else the ``hardware:`` lines of its log; "-" if none says."""
    from modules.hardware import kind

    segments = (counters or {}).get("hardware_segments") or []
    if segments:
        return "; ".join(f"{s.get('hardware')} from step {s.get('from_step')}" for s in segments)
    if isinstance((counters or {}).get("hardware"), dict):
        return kind(counters["hardware"])
    return "; ".join(_log_hardware(run)) or "-"


def _inflight(conditions: dict[str, list[str]], seeds: dict[str, list[int]], inflight: pathlib.Path | None):
    """(condition, seed) → its in-flight pack directory, matched by the directory's stored overrides or, without
    them, by its name (the run id: ``key=value`` pairs joined by commas)."""
    from analysis.study import find_runs, override_map

    if inflight is None or not inflight.is_dir():
        return {}
    out = {(n, s): r for n, by in find_runs(conditions, seeds, inflight).items() for s, r in by.items() if r}
    by_name = {tuple(sorted(override_map(d.name.split(",")).items(), key=str)): d
               for d in inflight.iterdir() if d.is_dir()}
    for name, ovr in conditions.items():
        for s in seeds[name]:
            key = tuple(sorted({**override_map(ovr), "seed": float(s)}.items(), key=str))
            if (name, s) not in out and key in by_name:
                out[(name, s)] = by_name[key]
    return out


def study_status(conditions: dict[str, list[str]], seeds: dict[str, list[int]], sweep_dir, store=None,
                 inflight=None) -> list[dict]:
    """One dict per (condition, seed), in the study's order: ``condition``, ``seed``, ``status``, ``run`` (its
    directory or None), ``step``, ``checkpoint_step``, ``total_steps``, ``hardware``, ``cpu_s`` (spent: stored
    runs), ``cpu_s_left`` (projected; None if unknown), ``rate`` (CPU-s per env step, or wall-s with
    ``rate_kind`` "wall") and ``estimate`` (how ``cpu_s_left`` was projected)."""
    from analysis.study import find_runs, finished

    sweep_dir = pathlib.Path(sweep_dir)
    dirs = [sweep_dir] + ([pathlib.Path(store)] if store is not None else [])
    found = find_runs(conditions, seeds, *dirs)
    packs = _inflight(conditions, seeds, pathlib.Path(inflight) if inflight is not None else None)
    rows = []
    for name in conditions:
        for s in seeds[name]:
            run = found[name][s]
            row = {"condition": name, "overrides": tuple(conditions[name]), "seed": s, "run": run, "step": None,
                   "checkpoint_step": None,
                   "total_steps": None, "hardware": "-", "cpu_s": None, "cpu_s_left": None, "rate": None,
                   "rate_kind": None, "estimate": None}
            if finished(run):
                summ = _summary(run)
                cpu = [summ.get(k) for k in ("train_cpu_s", "eval_cpu_s")]
                row.update(status=STORED, step=summ.get("step"), cpu_s_left=0.0,
                           cpu_s=sum(cpu) if all(isinstance(c, (int, float)) for c in cpu) else None,
                           hardware=_hardware(summ, run))
            elif run is not None and run.parent.resolve() == sweep_dir.resolve():
                ckpt, counters = _checkpoint_counters(run)
                last = _last_csv_row(run / "train.csv") or {}
                total = _total_steps(run)
                step = last.get("step", (counters or {}).get("step"))
                row.update(status=RUNNING, step=None if step is None else int(step), total_steps=total,
                           hardware=_hardware(counters, run))
                if counters is not None:
                    row["checkpoint_step"] = int(counters.get("step", 0))
                    if row["checkpoint_step"] > 0 and counters.get("train_cpu_s"):
                        row.update(rate=float(counters["train_cpu_s"]) / row["checkpoint_step"], rate_kind="cpu")
                if row["rate"] is None and last.get("step") and last.get("wall_s"):
                    row.update(rate=last["wall_s"] / last["step"], rate_kind="wall")
                if row["rate"] is not None and total is not None:
                    row["cpu_s_left"] = max(total - (row["step"] or 0), 0) * row["rate"]
                    row["estimate"] = f"{row['rate'] * 1000:.1f} {row['rate_kind']}-s per 1k steps"
            elif (name, s) in packs:
                row.update(status=PACKED, run=packs[(name, s)])
            else:
                row.update(status=NOT_STARTED)
            rows.append(row)
    _project(rows)
    return rows


def _project(rows: list[dict]) -> None:
    """Fill ``cpu_s_left`` of the runs not started (and packed ones) from the stored runs' CPU time."""
    spent = [r for r in rows if r["status"] == STORED and r["cpu_s"]]
    study_mean = sum(r["cpu_s"] for r in spent) / len(spent) if spent else None
    for r in rows:
        if r["status"] not in (NOT_STARTED, PACKED):
            continue
        own = [x["cpu_s"] for x in spent if x["overrides"] == r["overrides"]]   # its condition, or a copy of it
        if own:
            r["cpu_s_left"] = sum(own) / len(own)
            r["estimate"] = f"mean of {len(own)} stored run(s) of its overrides"
        elif study_mean is not None:
            r["cpu_s_left"] = study_mean
            r["estimate"] = f"~ mean of the study's {len(spent)} stored run(s): none of this condition yet"
        if r["status"] == PACKED and r["cpu_s_left"] is not None:
            r["estimate"] = "a whole run's, at most: " + r["estimate"]


def format_status(study: str, rows: list[dict]) -> str:
    """The table ``--status`` prints, and the totals line."""
    def fmt(x, f="{}"):
        return "-" if x is None else f.format(x)

    head = ("condition", "seed", "status", "step", "checkpoint", "hardware", "CPU-h left", "projected from")
    table = [head] + [(r["condition"], str(r["seed"]), r["status"], fmt(r["step"]), fmt(r["checkpoint_step"]),
                       r["hardware"], fmt(None if r["cpu_s_left"] is None else r["cpu_s_left"] / 3600, "{:.2f}"),
                       r["estimate"] or ("done" if r["status"] == STORED else "-")) for r in rows]
    widths = [max(len(line[i]) for line in table) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(line, widths)).rstrip() for line in table]
    count = {k: sum(r["status"] == k for r in rows) for k in (STORED, RUNNING, PACKED, NOT_STARTED)}
    left = [r["cpu_s_left"] for r in rows if r["status"] != STORED]
    known = [x for x in left if x is not None]
    hours = sum(known) / 3600 if known else math.nan
    unknown = len(left) - len(known)
    guessed = sum(bool(r["estimate"] and "~" in r["estimate"]) for r in rows)
    lines.append(f"{study}: {count[STORED]}/{len(rows)} runs done, {count[RUNNING]} in progress, {count[PACKED]} "
                 f"in progress (packed), {count[NOT_STARTED]} not started; projected CPU time left "
                 f"{hours:.1f} CPU-h" + (f" (+ {unknown} run(s) with no estimate)" if unknown else "")
                 + (f"; {guessed} of them projected from other conditions' runs (~), an underestimate where those "
                    "are cheaper (a variance-penalised arm costs more than a plain one)" if guessed else ""))
    return "\n".join(lines)
