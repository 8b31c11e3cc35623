"""Rewrite committed evaluation trajectories (``*.traj.pt``) in the compact form, in place, and record what they
held before.

    python scripts/compact_trajectories.py results --fingerprints tests/data/stored_trajectories.json

Each file is read (version 1 or 2), its tensors' SHA-256 and :func:`analysis.metrics.population_metrics` (no mouse
reference; ``matched_n`` = its episode count) are taken on the original, it is saved with
:data:`cellworld.trajectory_codec.APPROXIMATE_ROLLOUT` (file times kept) and read back. ``--fingerprints`` writes
those records (``tests/test_trajectory_codec.py`` checks the converted files against them); the table printed is
the size of every run directory's files before and after. Run it from the repository root.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import sys

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.metrics import population_metrics  # noqa: E402
from cellworld.trajectory import Trajectories  # noqa: E402
from cellworld.trajectory_codec import APPROXIMATE_ROLLOUT, tensor_digest  # noqa: E402
from cellworld.world import World  # noqa: E402


def digests(tr: Trajectories) -> dict[str, str]:
    """:func:`tensor_digest` of every tensor, and the SHA-256 of the metadata's JSON."""
    out = {k: tensor_digest(v) for k, v in tr.steps.items()} | {k: tensor_digest(v) for k, v in tr.episodes.items()}
    return out | {"meta": hashlib.sha256(json.dumps(tr.meta, sort_keys=True).encode()).hexdigest()}


def run_bytes(run: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in run.rglob("*") if p.is_file())


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("roots", nargs="+", type=pathlib.Path)
    ap.add_argument("--fingerprints", type=pathlib.Path, help="write the originals' records to this JSON file")
    ap.add_argument("--no-metrics", action="store_true", help="skip the (slow) metrics of the originals")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    files = sorted(p for r in args.roots for p in (r.rglob("*.traj.pt") if r.is_dir() else [r]))
    runs = sorted({p.parent for p in files})
    before = {r: run_bytes(r) for r in runs}
    old = json.loads(args.fingerprints.read_text()) if args.fingerprints and args.fingerprints.exists() else {}
    records = {}
    for p in files:
        name = str(p.resolve().relative_to(ROOT))
        if name in old and torch.load(p, weights_only=True).get("version") == 2:
            records[name] = old[name]          # converted before: keep the record of its original
            continue
        tr = Trajectories.load(p)
        rec = {"bytes_before": p.stat().st_size, "original": digests(tr)}
        if not args.no_metrics:
            world = World.load(tr.meta.get("world", "21_05"))
            rec["metrics"] = population_metrics(tr, None, world, matched_n=len(tr))
        st = p.stat()
        tr.save(p, approximate=APPROXIMATE_ROLLOUT)
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))
        back = Trajectories.load(p)
        rec["stored"] = digests(back)
        rec["bytes_after"] = p.stat().st_size
        rec["max_abs_change"] = {k: float((back[k].double() - tr[k].double()).abs().max()) if tr[k].numel() else 0.0
                                 for k in tr.steps.keys() if rec["stored"][k] != rec["original"][k]}
        records[name] = rec
        print(f"{p}: {rec['bytes_before']} -> {rec['bytes_after']} bytes; changed (float16): "
              f"{rec['max_abs_change'] or 'none'}", flush=True)
    print("\nrun directory | bytes before | bytes after")
    for r in runs:
        print(f"{r} | {before[r]} | {run_bytes(r)}")
    if args.fingerprints:
        args.fingerprints.parent.mkdir(parents=True, exist_ok=True)
        args.fingerprints.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
