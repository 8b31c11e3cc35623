"""Rewrite committed evaluation trajectories (``*.traj.pt``) in the compact form, in place, checking that every
metric input is kept bit for bit, and record what they held before.

    python scripts/compact_trajectories.py results --fingerprints tests/data/stored_trajectories.json

Run it from the repository root after a stored run written by an older version lands in ``results/`` (a study
session on older code stores version-2 files; ``tests/test_trajectory_codec.py`` fails until they are converted).
Each file is read (version 1, 2 or 3; a file already in the current version with a record is skipped); the record
of its original (kept from ``--fingerprints`` when the file was converted before, else taken now, from
``--originals <sweep dir>/<run id>/<file>`` when that lossless file exists) holds its tensors' SHA-256 (and the
prey x, y's: ``prey_xy``), the predator's spawn cells (:func:`analysis.spawn.spawn_cells`) and
:func:`analysis.metrics.population_metrics` (no mouse reference; ``matched_n`` = its episode count). The file is
encoded with :data:`cellworld.trajectory_codec.APPROXIMATE_ROLLOUT` into a temporary file, read back and checked:
every metric input (:data:`METRIC_INPUTS`, the prey x, y, the metadata) equals the original's bit for bit, the spawn
cells are the same and (unless ``--no-metrics``) the metrics equal the recorded ones; only then does it replace the
file (file times kept). ``max_abs_change`` bounds each changed key's largest change from the original (the sum
over the conversions it went through). The table printed is the size of every run directory's files before and after.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pathlib
import sys

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.metrics import population_metrics  # noqa: E402
from analysis.spawn import spawn_cells  # noqa: E402
from cellworld.trajectory import Trajectories  # noqa: E402
from cellworld.trajectory_codec import APPROXIMATE_ROLLOUT, VERSION, tensor_digest  # noqa: E402
from cellworld.world import World  # noqa: E402

#: what the metrics read, kept bit for bit (the prey pose's x, y: ``prey_xy``; its heading is rendered only)
METRIC_INPUTS = ("prey_xy", "predator_visible", "puffed", "goal_reached", "mask", "done", "reward", "length",
                 "episode_id", "seed", "env_index", "meta")


def digests(tr: Trajectories) -> dict[str, str]:
    """:func:`tensor_digest` of every tensor and of the prey's x, y (``prey_xy``), and the SHA-256 of the
    metadata's JSON."""
    out = {k: tensor_digest(v) for k, v in tr.steps.items()} | {k: tensor_digest(v) for k, v in tr.episodes.items()}
    out["prey_xy"] = tensor_digest(tr["prey_pose"][..., :2].contiguous())
    return out | {"meta": hashlib.sha256(json.dumps(tr.meta, sort_keys=True).encode()).hexdigest()}


def metrics(tr: Trajectories) -> dict[str, float]:
    return population_metrics(tr, None, World.load(tr.meta.get("world", "21_05")), matched_n=len(tr))


def same_metrics(a: dict, b: dict) -> bool:
    """``b`` has every metric of ``a`` with the same value (NaN equals NaN)."""
    return all(k in b and (a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k]))) for k in a)


def run_bytes(run: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in run.rglob("*") if p.is_file())


def record_of(tr: Trajectories, with_metrics: bool) -> dict:
    """The record of an original file's content."""
    rec = {"original": digests(tr), "spawn_cells": spawn_cells(tr, World.load(tr.meta.get("world", "21_05"))).tolist()}
    if with_metrics:
        rec["metrics"] = metrics(tr)
    return rec


def convert(p: pathlib.Path, rec: dict | None, original: pathlib.Path | None, with_metrics: bool) -> dict:
    """Convert ``p`` in place (see the module docstring); its record (``rec``: the one kept from an earlier
    conversion, else None)."""
    st = p.stat()
    tr = Trajectories.load(p)
    world = World.load(tr.meta.get("world", "21_05"))
    now = digests(tr)
    if rec is None:
        src = Trajectories.load(original) if original is not None else tr
        rec = record_of(src, with_metrics) | {"bytes_before": st.st_size}
        if original is not None:
            rec["original_file"] = str(original)
    else:
        rec = dict(rec)
        rec["original"] = dict(rec["original"])
        if "prey_xy" not in rec["original"]:   # recorded before prey_xy: this file's prey pose is the original's
            if now["prey_pose"] != rec["original"]["prey_pose"]:
                raise SystemExit(f"{p}: its prey pose is not the recorded original's: cannot record prey_xy")
            rec["original"]["prey_xy"] = now["prey_xy"]
        rec.setdefault("spawn_cells", spawn_cells(tr, world).tolist())
        if with_metrics and "metrics" not in rec:
            rec["metrics"] = metrics(tr)
    for k in METRIC_INPUTS:                  # the file as it is holds the original's metric inputs
        if now[k] != rec["original"][k]:
            raise SystemExit(f"{p}: {k!r} is not what its recorded original held: not converted")
    tmp = p.with_name(p.name + ".compact.tmp")
    tr.save(tmp, approximate=APPROXIMATE_ROLLOUT)
    back = Trajectories.load(tmp)
    got = digests(back)
    bad = [k for k in METRIC_INPUTS if got[k] != rec["original"][k]]
    if spawn_cells(back, world).tolist() != rec["spawn_cells"]:
        bad.append("spawn_cells")
    if with_metrics and not same_metrics(rec["metrics"], metrics(back)):
        bad.append("metrics")
    if bad:
        tmp.unlink()
        raise SystemExit(f"{p}: the compact form changes {bad}: not converted")
    os.replace(tmp, p)
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
    rec["stored"] = got
    rec["bytes_after"] = p.stat().st_size
    orig = Trajectories.load(original) if original is not None else tr
    earlier = rec.get("max_abs_change", {})   # from the original to the file converted now: a bound adds them
    rec["max_abs_change"] = {k: earlier.get(k, 0.0) + (float((back[k].double() - orig[k].double()).abs().max())
                                                       if orig[k].numel() else 0.0)
                             for k in orig.steps.keys() if got[k] != rec["original"][k]}
    return rec


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("roots", nargs="+", type=pathlib.Path)
    ap.add_argument("--fingerprints", type=pathlib.Path, help="read and write the originals' records in this JSON file")
    ap.add_argument("--originals", type=pathlib.Path, action="append", default=[],
                    help="a sweep directory holding the lossless run directories (<run id>/<file>) of stored runs")
    ap.add_argument("--no-metrics", action="store_true", help="skip the (slow) metrics of the originals")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    files = sorted(p for r in args.roots for p in (r.rglob("*.traj.pt") if r.is_dir() else [r]))
    runs = sorted({p.parent for p in files})
    before = {r: run_bytes(r) for r in runs}
    old = json.loads(args.fingerprints.read_text()) if args.fingerprints and args.fingerprints.exists() else {}
    records = dict(old)
    for p in files:
        name = str(p.resolve().relative_to(ROOT))
        if name in old and torch.load(p, weights_only=True).get("version") == VERSION:
            continue                            # converted before: its record stays
        original = next((d / p.parent.name / p.name for d in args.originals if (d / p.parent.name / p.name).is_file()),
                        None)
        rec = convert(p, old.get(name), original if name not in old else None, not args.no_metrics)
        records[name] = rec
        print(f"{p}: {rec['bytes_before']} -> {rec['bytes_after']} bytes; changed: {rec['max_abs_change'] or 'none'}",
              flush=True)
        if args.fingerprints:               # after every file: an interrupted run keeps what it did
            args.fingerprints.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n")
    print("\nrun directory | bytes before | bytes after")
    for r in runs:
        print(f"{r} | {before[r]} | {run_bytes(r)}")
    if args.fingerprints:
        args.fingerprints.parent.mkdir(parents=True, exist_ok=True)
        args.fingerprints.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
