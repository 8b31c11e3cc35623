"""The committed-run store of a study: every finished run's light outputs, copied as the run ends.

A study that sets ``store: true`` (``conf/study/paper_regime.yaml``) keeps, for each finished run, the files its
report is made from in ``<store>/<run id>/`` (``results/<study>/runs/`` by default; the run id is the run
directory's name, i.e. its overrides): :func:`light_files` (``eval.csv``, ``train.csv``, ``summary.json``, the
evaluation trajectories ``*.traj.pt``, in the compact form (:func:`compact_copy`), and the stored
``.hydra/config.yaml`` and ``overrides.yaml``), never checkpoints, replay buffers, locks or logs; and only regular
files inside the run directory (a link is skipped, with a message). Committed, the store is what a fresh clone
continues from:
``python -m study.reproduce`` skips every (condition, seed) whose stored run finished and the report is
re-made from the store where the sweep directory lacks a run.

:class:`StoreRuns` is the Hydra callback that exports a run when its job ends, in the job's own process: a
multirun's first run is stored as soon as it ends, whatever the launcher (joblib workers, SLURM jobs), and two
jobs never write the same directory. :func:`export` copies into a temporary directory and renames it into
place, ``summary.json`` last, so a reader never sees a half-copied run as finished, and deletes the run's packed
in-flight state (``<store>/../inflight/<run id>/``, :mod:`study.inflight`), which the stored run supersedes.
"""
from __future__ import annotations

import os
import pathlib
import shutil
import sys

from hydra.experimental.callback import Callback

from .inflight import INFLIGHT, drop

#: the light outputs of a run directory (globs relative to it): what the study's analysis reads
LIGHT = ("*.csv", "*.traj.pt", ".hydra/config.yaml", ".hydra/overrides.yaml", "summary.json")


def light_files(run_dir, skipped: list | None = None) -> list[pathlib.Path]:
    """The run's light files (:data:`LIGHT`), relative to ``run_dir``, ``summary.json`` last: regular files inside
    the run directory only. A link (to a file, or a linked ``.hydra`` folder) is left out and appended to
    ``skipped``: a run directory may come from someone else, and its links may point at any file of yours."""
    run_dir = pathlib.Path(run_dir)
    out = []
    for pattern in LIGHT:
        for p in sorted(run_dir.glob(pattern)):
            rel = p.relative_to(run_dir)
            if any((run_dir / part).is_symlink() for part in _prefixes(rel)):
                if skipped is not None:
                    skipped.append(rel)
            elif p.is_file():
                out.append(rel)
    return out


def _prefixes(rel: pathlib.Path) -> list[pathlib.Path]:
    """``a/b/c`` → ``a``, ``a/b``, ``a/b/c``."""
    return [pathlib.Path(*rel.parts[:i + 1]) for i in range(len(rel.parts))]


def compact_copy(src, dest) -> None:
    """Copy an evaluation trajectory file in the compact form the store keeps (a run trained by an older version
    wrote the version-1 form; every metric input stays bit for bit, see :mod:`cellworld.trajectory_codec`),
    keeping its file times. A file that is not a readable trajectory is copied as it is: the report that reads it
    names it."""
    from cellworld.trajectory import Trajectories
    from cellworld.trajectory_codec import APPROXIMATE_ROLLOUT

    try:
        traj = Trajectories.load(src)
    except ValueError:
        shutil.copy2(src, dest)
        return
    traj.save(dest, approximate=APPROXIMATE_ROLLOUT)
    shutil.copystat(src, dest)


def export(run_dir, store) -> pathlib.Path | None:
    """Copy a finished run's light files to ``<store>/<run dir name>/`` (replacing an older copy); None, nothing
    copied, when the run has not finished. File times are kept (the study's wall-clock line reads them)."""
    from analysis.study import finished

    run_dir, store = pathlib.Path(run_dir), pathlib.Path(store)
    if not finished(run_dir):
        return None
    dest = store / run_dir.name
    tmp = store / f".{run_dir.name}.{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    skipped: list[pathlib.Path] = []
    for rel in light_files(run_dir, skipped):
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        if rel.name.endswith(".traj.pt"):
            compact_copy(run_dir / rel, tmp / rel)
        else:
            shutil.copy2(run_dir / rel, tmp / rel, follow_symlinks=False)
    for rel in skipped:
        print(f"store: skipped {run_dir / rel}: a link (only regular files inside the run directory are stored)",
              file=sys.stderr, flush=True)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    drop(store.parent / INFLIGHT, run_dir.name)   # stored: its in-flight state (study.inflight) is obsolete
    return dest


class StoreRuns(Callback):
    """Hydra callback: when a job ends, :func:`export` its run directory into ``dir`` (``hydra.callbacks``; set by
    ``study.reproduce`` for a study with a store). A failed copy is reported, not raised: the run itself is
    intact in the sweep directory and the next ``study.reproduce`` launch exports it."""

    def __init__(self, dir: str) -> None:
        self.dir = pathlib.Path(dir)

    def on_job_end(self, config, job_return, **kwargs) -> None:
        run_dir = config.hydra.runtime.output_dir
        try:
            dest = export(run_dir, self.dir)
        except OSError as e:
            print(f"store: could not copy {run_dir} to {self.dir} ({e})", file=sys.stderr, flush=True)
            return
        if dest is not None:
            print(f"store: {dest}", flush=True)
