"""``python -m training.policy_kl``: the policy-KL table between a reference ("mouse") policy and trained agents.

    python -m training.policy_kl reference=<iql run dir> 'agents=[<run dir>,<run dir>,...]'

Loads each training run's agent (:func:`training.evaluate.load_agent`) and compares it with the reference on the
reference's own training states (the mouse data); the definitions are those of :mod:`analysis.policy_kl`. Writes
``kl.json`` and ``kl.md`` into the Hydra run directory and prints the table.
"""
from __future__ import annotations

import os
import pathlib
import sys

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf
from tensordict import TensorDict

from analysis.jsonio import write_json
from analysis.policy_kl import (SENSITIVITY, _row, cell_distribution, episode_folds, heldout_kl, mix_grid,
                                to_layout)
from cellworld.listing import describe_dir
from cellworld.world import World
from replay.offline import build_offline_dataset

from . import run_dir as _run_dir  # noqa: F401  (registers the launch_id resolver of the output directory)
from .checkpoint import CheckpointError
from .evaluate import load_agent
from .targets import TargetError

os.environ.setdefault("RL_WARNINGS", "0")


def kl_table(reference: str, agents, states=None, samples: int = 64, smoothing: float = 1e-3, seed: int = 0,
             device="cpu", definition: str = "heldout", sensitivity=SENSITIVITY, folds: int = 5,
             grid: torch.Tensor | None = None) -> tuple[list[dict], dict]:
    """Rows of KL(π_reference ‖ π_agent) for training run directories, over ``states`` (data paths; ``None``: the
    reference run's training data): {agent, experiment, run, layout, kl_nats (the ``definition``: "heldout" or
    "fixed"), kl_heldout, w, fold_w, cv_loglik, loglik, w_at_upper_bound, kl_fixed, kl_fixed_sensitivity,
    marginal_kl_legacy, marginal_kl_legacy_softmax}; the first row is the uniform policy (a baseline, ``run``
    None). Returns (rows, meta) with meta = {states, episodes, reference_categorical, reference_min_prob,
    reference_cv_loglik (in-sample), ...}. The held-out columns need states with the mouse's int cell actions."""
    if definition not in ("heldout", "fixed"):
        raise ValueError(f"definition must be 'heldout' or 'fixed', got {definition!r}")
    grid = mix_grid() if grid is None else grid
    torch.manual_seed(seed)
    ref_cfg, ref = load_agent(reference, device)
    world = World.load(ref_cfg["env"].get("world", "21_05")).to(device)
    paths = states if states is not None else (ref_cfg.get("data") or {}).get("paths")
    if states is None and ref_cfg.get("data") is None:
        raise ValueError(f"{reference} is not an offline run: pass states=[<mouse episodes or rollouts>]")
    data = build_offline_dataset(paths, observation="full11", world=world.name, device=device)
    obs11 = data["observation"]
    act = data.get("action", None)
    actions = groups = None
    if act is not None and not act.dtype.is_floating_point and act.dim() == 1:
        actions, groups = act.long().cpu(), data["episode"].cpu()
    elif definition == "heldout":
        raise ValueError("the held-out definition needs (state, cell action) pairs of mice: pass states=<mouse data> "
                         "or definition=fixed")
    ref_layout = ref_cfg["env"].get("observation", "paper10")
    ref_categorical = hasattr(ref, "policy_probs") and ref.policy_probs(
        TensorDict({"observation": to_layout(obs11[:1], ref_layout)}, batch_size=[1], device=obs11.device)) is not None
    p_ref = cell_distribution(ref, obs11, ref_layout, world, samples).cpu()
    args = (actions, groups, smoothing, sensitivity, grid, folds, seed, definition)
    uniform = torch.full_like(p_ref, 1.0 / p_ref.shape[-1])
    rows = [dict(_row("uniform (baseline)", "-", p_ref, uniform, *args), experiment="uniform", run=None)]
    for run in agents:
        cfg, agent = load_agent(run, device)
        exp = cfg.get("experiment_name") or cfg["agent"]["_target_"].rsplit(".", 1)[-1]
        layout = cfg["env"].get("observation", "paper10")
        p = cell_distribution(agent, obs11, layout, world, samples).cpu()
        rows.append(dict(_row(f"{exp} ({pathlib.Path(run).name})", layout, p_ref, p, *args), experiment=exp,
                         run=str(run), in_sample=pathlib.Path(run).resolve() == pathlib.Path(reference).resolve()))
    meta = {"states": int(obs11.shape[0]),
            "episodes": None if groups is None else int(groups.unique().numel()),
            "folds": None if groups is None else int(episode_folds(groups, folds, seed).max()) + 1,
            "definition": definition, "reference_categorical": bool(ref_categorical),
            "reference_min_prob": float(p_ref.min()), "reference_zero_entries": int((p_ref == 0).sum()),
            "smoothing": float(smoothing), "grid": [float(g) for g in grid], "sensitivity": [float(e) for e in sensitivity]}
    if actions is not None:
        meta["reference_cv_loglik_in_sample"] = heldout_kl(p_ref, p_ref, actions, groups, grid, folds, seed)[
            "cv_loglik"]
    return rows, meta


def _f(x, fmt=".4f") -> str:
    return "–" if x is None else format(x, fmt)


def format_table(rows: list[dict], reference: str, meta: dict) -> str:
    """Markdown: the main table, the ε-sensitivity table and (for experiments with several runs) means ± s.d."""
    n, held = meta["states"], "kl_heldout" in rows[0]
    out = [f"KL(π_ref ‖ π_agent), nats, mean over {n} states; reference: {reference}; primary definition: "
           f"{meta['definition']}"]
    if held:
        out.append(f"held-out: w* on {{0}} ∪ logspace({meta['grid'][1]:g}, {meta['grid'][-1]:g}) by the mouse actions' log-likelihood, CV over "
                   f"{meta['episodes']} episodes in {meta['folds']} folds; reference's own (in-sample) log-lik/step "
                   f"{meta['reference_cv_loglik_in_sample']:.4f}; uniform: −log F = {rows[0]['cv_loglik']:.4f}")
    out += ["", "| agent | obs | KL (held-out w*) | w* | w per fold | CV log-lik/step | KL fixed ε (" +
            f"{meta.get('smoothing', '')}" + ") | marginal KL (legacy) | marginal KL (legacy, softmax) |",
            "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        folds = ", ".join(f"{w:.2g}" for w in r.get("fold_w", []))
        bound = " (bound)" if r.get("w_at_upper_bound") and r["run"] is not None else ""
        mark = " (in-sample)" if r.get("in_sample") else ""
        out.append(f"| {r['agent']}{mark} | {r['layout']} | {_f(r.get('kl_heldout'))} | {_f(r.get('w'), '.3g')}{bound} "
                   f"| {folds} | {_f(r.get('cv_loglik'))} | {r['kl_fixed']:.4f} | {r['marginal_kl_legacy']:.4f} | "
                   f"{r['marginal_kl_legacy_softmax']:.3g} |")
    eps = list(rows[0]["kl_fixed_sensitivity"])
    out += ["", "Sensitivity of the fixed-ε KL (both sides smoothed) to ε, against the held-out definition:", "",
            "| agent | " + " | ".join(f"ε = {e}" for e in eps) + " | held-out |",
            "|---|" + "---|" * (len(eps) + 1)]
    for r in rows:
        out.append(f"| {r['agent']} | " + " | ".join(f"{r['kl_fixed_sensitivity'][e]:.4f}" for e in eps) +
                   f" | {_f(r.get('kl_heldout'))} |")
    groups: dict[str, list[dict]] = {}
    for r in rows[1:]:
        groups.setdefault(r["experiment"], []).append(r)
    multi = {k: v for k, v in groups.items() if len(v) > 1}
    if multi:
        def ms(v, key):
            x = torch.tensor([r[key] for r in v if r.get(key) is not None], dtype=torch.float64)
            return "–" if x.numel() == 0 else f"{float(x.mean()):.4f} ± {float(x.std()):.4f}"
        out += ["", "Mean ± s.d. over runs:", "", "| experiment | runs | KL (held-out w*) | CV log-lik/step | "
                "KL fixed ε | " + " | ".join(f"ε = {e}" for e in eps) + " |", "|---|---|---|---|---|" + "---|" * len(eps)]
        for k, v in multi.items():
            sens = " | ".join(ms([{"x": r["kl_fixed_sensitivity"][e]} for r in v], "x") for e in eps)
            out.append(f"| {k} | {len(v)} | {ms(v, 'kl_heldout')} | {ms(v, 'cv_loglik')} | {ms(v, 'kl_fixed')} | {sens} |")
    return "\n".join(out)


def main() -> None:
    @hydra.main(version_base="1.3", config_path="../conf", config_name="policy_kl")
    def app(cfg) -> None:
        torch.set_num_threads(int(cfg.num_threads))
        agents = list(cfg.agents)
        if not agents:
            raise ValueError("pass agents=[<training run dir>, ...] to compare with the reference")
        states = OmegaConf.to_container(cfg.states) if cfg.states is not None else None
        sens = [float(e) for e in cfg.sensitivity]
        grid = mix_grid(float(cfg.mix.lo), float(cfg.mix.hi), int(cfg.mix.n))
        try:
            rows, meta = kl_table(cfg.reference, agents, states, int(cfg.samples), float(cfg.smoothing),
                                  int(cfg.seed), cfg.device, str(cfg.definition), sens, int(cfg.folds), grid)
        except (CheckpointError, TargetError) as e:  # a run directory that cannot be loaded: one line, exit 2
            print(f"error: {e}", file=sys.stderr, flush=True)
            sys.exit(2)
        out = pathlib.Path(HydraConfig.get().runtime.output_dir)
        write_json(out / "kl.json", {"reference": cfg.reference, "samples": cfg.samples, **meta, "rows": rows})
        table = format_table(rows, cfg.reference, meta)
        (out / "kl.md").write_text(table + "\n")
        print(table)
        print(describe_dir(out))

    app()


if __name__ == "__main__":
    from analysis.stored import check_arguments

    check_arguments(sys.argv[1:])   # before Hydra parses them
    main()
