"""How well a coarse VP grid estimates the exact variance penalty, on trained models and their own replay states.

    python benchmarks/vp_grid_fidelity.py <run dir> [<run dir> ...] --states 2048 --grids 4 20 --json out.json

For each variance-penalised TD-MPC2 run: load its checkpoint (model and replay buffer), draw ``--states`` next
observations from its replay buffer, encode them, and compute the per-state penalty α·clamp(Var, 0, max) with each
grid size (the run's other VP options unchanged). Prints, per run, the Pearson and Spearman correlation of each
coarse grid's penalty with the finest grid's, the ratio of their means, and the median per-state ratio.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = a.argsort().argsort().double(), b.argsort().argsort().double()
    return float(torch.corrcoef(torch.stack([ra, rb]))[0, 1])


def measure(run_dir, grids, states: int, seed: int = 0) -> dict:
    from losses.value_estimators import VariancePenalizedTarget
    from training.run_dir import stored_config
    from training.trainer import Trainer

    cfg = stored_config(run_dir)
    if cfg is None or (cfg.get("value") or {}).get("_target_") != "losses.VariancePenalizedTarget":
        raise SystemExit(f"{run_dir}: not a variance-penalised run")
    t = Trainer(cfg, run_dir)
    t.load()
    wm = t.agent.world_model
    g = torch.Generator().manual_seed(seed)
    n = len(t.rb)
    idx = torch.randint(n, (min(states, n),), generator=g)
    obs = t.rb.storage[idx]["next", "observation"]
    opts = {k: v for k, v in cfg["value"].items() if k not in ("grid_size", "_target_", "_partial_")}
    with torch.no_grad():
        z = wm.encode(obs)
        pen = {G: VariancePenalizedTarget(wm, grid_size=int(G), **opts).penalty(z).flatten().double()
               for G in grids}
    ref = pen[max(grids)]
    out = {"run": str(run_dir), "states": int(len(idx)), "step": int(t.counters["step"]),
           "reference_grid": int(max(grids)), "mean_penalty": {str(G): float(p.mean()) for G, p in pen.items()},
           "grids": {}}
    for G, p in pen.items():
        if G == max(grids):
            continue
        ok = ref > 0
        out["grids"][str(G)] = {"pearson": float(torch.corrcoef(torch.stack([p, ref]))[0, 1]),
                                "spearman": _spearman(p, ref),
                                "mean_ratio": float(p.mean() / ref.mean()),
                                "median_ratio": float((p[ok] / ref[ok]).median()) if ok.any() else float("nan")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--grids", type=int, nargs="+", default=[3, 4, 5, 20])
    ap.add_argument("--states", type=int, default=2048)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    results = [measure(r, sorted(set(args.grids)), args.states) for r in args.runs]
    ref = max(args.grids)
    print(f"| run | states | grid | Pearson r | Spearman ρ | mean ratio | median ratio (vs {ref}×{ref}) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in results:
        for G, m in r["grids"].items():
            print(f"| {pathlib.Path(r['run']).name} | {r['states']} | {G}×{G} | {m['pearson']:.3f} | "
                  f"{m['spearman']:.3f} | {m['mean_ratio']:.3f} | {m['median_ratio']:.3f} |")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
