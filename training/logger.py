"""``RunLogger``: CSV files that always work, plus optional offline wandb.

Writes ``<run_dir>/train.csv`` and ``<run_dir>/eval.csv`` (one row per log call, columns fixed by the first row of
each file: ``step`` = env steps so far, then the metrics). On resume, rows logged after the checkpoint's step are
dropped first, so a resumed run's CSVs read as one uninterrupted run. wandb (``logger=wandb``) defaults to
``WANDB_MODE=offline`` and writes under ``<run_dir>/wandb``; ``wandb sync`` uploads it later.
"""
from __future__ import annotations

import csv
import os
import pathlib
from dataclasses import dataclass
from typing import Optional


@dataclass
class WandbOptions:
    """The options of ``RunLogger``'s ``wandb`` (a mapping of these keys; ``logger=wandb``)."""

    mode: str = "offline"                     # offline | online | disabled (WANDB_MODE, if unset)
    project: str = "micebench"
    name: Optional[str] = None
    group: Optional[str] = None
    id: Optional[str] = None                  # resume this wandb run


class RunLogger:
    def __init__(self, run_dir, wandb: WandbOptions | None = None, config: dict | None = None,
                 resume_step: int | None = None):
        self.dir = pathlib.Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._columns: dict[str, list[str]] = {}
        if resume_step is not None:
            for name in ("train", "eval"):
                self._truncate(name, resume_step)
        self.wandb = None
        if wandb:
            os.environ.setdefault("WANDB_MODE", wandb.get("mode", "offline"))
            os.environ.setdefault("WANDB_SILENT", "true")
            import wandb as wb

            self.wandb = wb.init(project=wandb.get("project", "micebench"), name=wandb.get("name"),
                                 group=wandb.get("group"), dir=str(self.dir), config=config,
                                 id=wandb.get("id"), resume="allow")

    def _path(self, name: str) -> pathlib.Path:
        return self.dir / f"{name}.csv"

    def _truncate(self, name: str, step: int) -> None:
        path = self._path(name)
        if not path.exists():
            return
        with path.open() as f:
            rows = list(csv.DictReader(f))
            fields = rows[0].keys() if rows else None
        with path.open("w", newline="") as f:
            if fields is None:
                return
            w = csv.DictWriter(f, fieldnames=list(fields))
            w.writeheader()
            w.writerows(r for r in rows if int(float(r["step"])) <= step)
        self._columns[name] = list(fields)

    def log(self, name: str, step: int, metrics: dict) -> None:
        row = {"step": int(step), **{k: (round(v, 6) if isinstance(v, float) else v) for k, v in metrics.items()}}
        path = self._path(name)
        cols = self._columns.get(name)
        if cols is None and path.exists() and path.stat().st_size:
            with path.open() as f:
                cols = next(csv.reader(f))
        new = cols is None
        if new:
            cols = list(row)
        self._columns[name] = cols
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        if self.wandb is not None:
            self.wandb.log({f"{name}/{k}": v for k, v in metrics.items()}, step=int(step))

    def close(self) -> None:
        if self.wandb is not None:
            self.wandb.finish()
            self.wandb = None
