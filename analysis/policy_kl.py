"""Policy KL between a reference ("mouse") policy and an agent, over the discrete cell actions.

Each policy's distribution π(·|s) over the F = 295 free cells is built the same way for every definition:

* categorical policies (BC, IQL): the softmax of their logits, exactly (float32 logits; every entry is > 0 unless
  the softmax underflows, and a zero *reference* entry is harmless: it contributes 0 · log 0 = 0 to the KL);
* every other policy: ``samples`` (64) draws per state of its own policy (SAC: its Gaussian; DQN/CQL: greedy;
  TD-MPC2: the policy prior), mapped onto cells by the env's own snapping — a continuous (x, y, wait) action is
  the free cell its destination snaps to, a wait (> 0.5) is the prey's current cell — and counted.

States: by default those of the reference policy's own training data, i.e. the mouse (state, action) pairs; each
policy reads the observation layout it was trained on (states are stored in the 11-field layout and the
privileged predator–prey distance, field 7, is dropped for 10-field policies). Direction: *reference first*,
KL(π_ref ‖ π), in nats — how surprised the agent would be by the mouse policy's choices.

**Primary: held-out smoothing** (``heldout_kl``). An agent that puts no mass on a cell the reference uses has an
infinite KL, so the agent side must be smoothed — and with a fixed amount the number mostly measures that amount
(an always-disagreeing greedy agent scores ≈ −log ε + const). Instead the amount is *fitted per agent to the
mouse data*: the agent's policy is mixed with the uniform policy U,

    π_w(·|s) = (1 − w) π(·|s) + w / F,

and w is chosen on the grid {0} ∪ logspace(1e-6, 1, 31) (``mix_grid``; 5 points a decade) by maximising the mean
log-likelihood Σ log π_w(a|s) / N of the mouse transitions (s, a) (ties, within 1e-12 relative: the smallest w).
w = 0 is allowed and is chosen whenever no smoothing helps; w = 1 (the uniform policy) whenever the agent's
policy carries no information about the mouse actions. The reported numbers are

* ``kl_nats`` = E_s KL(π_ref(·|s) ‖ π_w*(·|s)), w* the maximiser over *all* mouse transitions, reference side
  unsmoothed (it is the exact softmax of a categorical policy; a sampled reference is used as its histogram, also
  unsmoothed: zeros on the reference side never make the KL infinite, and ``reference_categorical`` in the
  output says which case applies);
* ``cv_loglik`` = the cross-validated mean log-likelihood of the mouse actions per step (nats), an ε-free
  comparison in its own right: the mouse *episodes* are split into K = min(``folds`` (5), #episodes) folds
  (episodes permuted with ``seed``, dealt round-robin; with the two shipped mouse episodes this is
  leave-one-episode-out), for each fold w is chosen on the other folds and the held-out fold is scored with it,
  and the log-likelihoods of all held-out transitions are averaged. Folds are over episodes, not transitions,
  because consecutive steps of one episode are strongly correlated. The uniform policy scores −log F = −5.687;
  higher is better. The reference's own value is in-sample (it was trained on these transitions), so it is an
  optimistic ceiling, not a held-out score.

So an agent that never predicts the mouse's cell (an always-disagreeing greedy agent) gets w* = 1
(``w_at_upper_bound``), KL = KL(π_ref ‖ U) and log-likelihood −log F: exactly the "uniform (baseline)" row of the
table, whatever ε. Held-out w* is a property of the agent *and* the data, and the value of ``samples`` matters for
sampled policies (fewer samples, more empty cells, larger w*). For identical policies KL(π ‖ π_w) ≤ −log(1 − w),
and it is 0 when w* = 0. A narrower grid (``mix.hi`` < 1) caps w and hence bounds how far a useless agent is
pulled towards uniform; the output flags a w* on the grid's top.

**Fixed ε** (``policy_kl``, ``definition=fixed``; the former primary): additive smoothing ``(p + ε)/(1 + F·ε)``
on *both* sides, ε = ``smoothing`` (1e-3). On the agent side this is the same family as the mixture, with
w = F·ε / (1 + F·ε) (ε = 1e-2, 1e-3, 1e-4, 1e-6 ↔ w = 0.747, 0.228, 0.0287, 2.95e-4), but w is imposed rather
than fitted; the output's sensitivity table gives this KL at every ε in ``sensitivity`` (1e-2, 1e-3, 1e-4, 1e-6).

**Legacy** (``marginal_kl``, the Cellworld_Offline recipe, labelled as such): KL between the two *marginal* action
histograms (π averaged over the states), aligned over all F actions, fixed-ε smoothing. ``softmax=True`` adds the
original's softmax over the probability vectors, which flattens them towards uniform (its README's values of
1e-7–1.2 come from that); report it only when reproducing it.

The paper reports 6.44 nats without a definition precise enough to recompute; a KL between policies is comparable
only under a stated definition (direction, state set, how a policy becomes a cell distribution, smoothing). Ours is
the primary one above; ``results/policy_kl/`` gives its values for trained agents.

CLI (a table of KL between the IQL "mouse policy" and each trained agent)::

    python -m analysis.policy_kl reference=<iql run dir> agents=[<run dir>,<run dir>,...]
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from cellworld.env import paper10_from_full11
from cellworld.world import World


def smooth(p: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """Additive smoothing over the last dim: (p + ε) / (1 + F·ε) for distributions p (rows summing to 1)."""
    if eps < 0:
        raise ValueError(f"smoothing must be >= 0, got {eps}")
    return (p + eps) / (1.0 + p.shape[-1] * eps)


def kl(p_ref: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """KL(p_ref ‖ p) in nats over the last dim (0 · log 0 = 0; +inf where p = 0 < p_ref)."""
    ratio = torch.where(p_ref > 0, p_ref * (p_ref.log() - p.log()), torch.zeros_like(p_ref))
    return ratio.sum(-1)


def counts_to_probs(cells: torch.Tensor, num_cells: int) -> torch.Tensor:
    """Cell indices [S, K] → empirical distributions [S, num_cells]."""
    s, k = cells.shape
    hist = torch.zeros(s, num_cells, dtype=torch.float64, device=cells.device)
    hist.scatter_add_(1, cells.long(), torch.ones_like(cells, dtype=torch.float64))
    return hist / k


def to_layout(obs11: torch.Tensor, layout: str) -> torch.Tensor:
    """11-field observations → the policy's layout (``paper10`` drops the predator–prey distance, field 7)."""
    if layout == "full11":
        return obs11
    if layout == "paper10":
        return paper10_from_full11(obs11)
    raise ValueError(f"unknown observation layout {layout!r}")


def actions_to_cells(actions: torch.Tensor, prey_xy: torch.Tensor, world: World, exact: bool = False) -> torch.Tensor:
    """Env actions [S, K] (discrete cell indices) or [S, K, 2|3] (continuous (x, y[, wait])) → free-cell indices
    [S, K], by the env's snapping; a wait is the cell of the prey's position ``prey_xy`` [S, 2]."""
    if not actions.dtype.is_floating_point:
        return actions.long()
    xy = actions[..., :2].to(torch.float64)
    if actions.shape[-1] == 3:
        here = prey_xy.to(torch.float64).unsqueeze(1).expand_as(xy)
        xy = torch.where((actions[..., 2:3] > 0.5), here, xy)
    cell_ids = world.snap(xy.reshape(-1, 2).clamp(0.0, 1.0), exact=exact)
    return world.action_of_cell[cell_ids].reshape(xy.shape[:-1])


@torch.no_grad()
def cell_distribution(policy, obs11: torch.Tensor, layout: str = "paper10", world: World | None = None,
                      samples: int = 64) -> torch.Tensor:
    """π(·|s) [S, F] over the free cells of ``world`` for states ``obs11`` [S, 11] (unsmoothed).

    ``policy`` is a micebench agent (``policy_probs`` / ``policy_actions``) or any TensorDict module that writes
    ``"action"`` for an ``"observation"`` batch (called once on the states repeated ``samples`` times)."""
    world = world if world is not None else World.load("21_05")
    obs = to_layout(obs11, layout)
    td = TensorDict({"observation": obs}, batch_size=obs.shape[:1], device=obs.device)
    probs = policy.policy_probs(td) if hasattr(policy, "policy_probs") else None
    if probs is not None:
        return probs.to(torch.float64)
    if hasattr(policy, "policy_actions"):
        acts = policy.policy_actions(td, samples)
    else:
        rep = td.expand(int(samples), *td.shape).reshape(-1).clone()
        a = policy(rep).get("action")
        acts = a.reshape(int(samples), *td.shape, *a.shape[1:]).transpose(0, 1)
    cells = actions_to_cells(acts, obs11[:, :2], world)
    return counts_to_probs(cells, world.num_free)


def policy_kl(p_ref: torch.Tensor, p: torch.Tensor, smoothing: float = 1e-3) -> float:
    """Fixed ε: E_s[KL(π_ref(·|s) ‖ π(·|s))] (nats) from per-state distributions [S, F], both smoothed."""
    return float(kl(smooth(p_ref, smoothing), smooth(p, smoothing)).mean())


def marginal_kl(p_ref: torch.Tensor, p: torch.Tensor, smoothing: float = 1e-3, softmax: bool = False) -> float:
    """Legacy (Cellworld_Offline): KL between the marginal action histograms (mean over states), smoothed;
    ``softmax`` applies the original's softmax to both probability vectors first."""
    m_ref, m = p_ref.mean(0), p.mean(0)
    if softmax:
        m_ref, m = m_ref.softmax(-1), m.softmax(-1)
    return float(kl(smooth(m_ref, smoothing), smooth(m, smoothing)))


SENSITIVITY = (1e-2, 1e-3, 1e-4, 1e-6)


def mix_grid(lo: float = 1e-6, hi: float = 1.0, n: int = 31) -> torch.Tensor:
    """The mixture weights searched: 0 and ``n`` log-spaced values from ``lo`` to ``hi`` (float64)."""
    if not 0 < lo < hi <= 1 or n < 1:
        raise ValueError(f"need 0 < lo < hi <= 1 and n >= 1, got lo={lo}, hi={hi}, n={n}")
    return torch.cat([torch.zeros(1, dtype=torch.float64),
                      torch.logspace(math.log10(lo), math.log10(hi), int(n), dtype=torch.float64)])


def mix_uniform(p: torch.Tensor, w: float) -> torch.Tensor:
    """(1 − w) p + w / F over the last dim."""
    if not 0 <= w <= 1:
        raise ValueError(f"mixture weight must be in [0, 1], got {w}")
    return (1.0 - w) * p + w / p.shape[-1]


def mixture_loglik(q: torch.Tensor, grid: torch.Tensor, num_cells: int) -> torch.Tensor:
    """log π_w(a|s) [N, G] for each transition and grid weight, from q = π(a|s) [N] (−inf where both are 0)."""
    q = q.to(torch.float64).unsqueeze(-1)
    g = grid.to(torch.float64).unsqueeze(0)
    return ((1.0 - g) * q + g / num_cells).log()


def episode_folds(groups: torch.Tensor, folds: int = 5, seed: int = 0) -> torch.Tensor:
    """Fold index [N] of each transition: its episode's (``groups``) fold; the episodes are permuted with ``seed``
    and dealt round-robin into K = min(folds, #episodes) folds. Needs ≥ 2 episodes and folds ≥ 2."""
    eps_ids, inverse = torch.unique(groups, return_inverse=True)
    k = min(int(folds), eps_ids.numel())
    if k < 2:
        raise ValueError(f"cross-validation needs >= 2 folds and >= 2 episodes, got folds={folds}, "
                         f"{eps_ids.numel()} episode(s)")
    perm = torch.randperm(eps_ids.numel(), generator=torch.Generator().manual_seed(int(seed)))
    fold_of_episode = torch.empty_like(perm)
    fold_of_episode[perm] = torch.arange(eps_ids.numel()) % k
    return fold_of_episode[inverse]


def _argmax_first(x: torch.Tensor, rtol: float = 1e-12) -> int:
    """The first index within ``rtol`` (relative) of the maximum: ties, rounding included, go to the smallest w."""
    best = x.max()
    if not torch.isfinite(best):
        return int(x.argmax())
    return int(torch.nonzero(x >= best - rtol * max(1.0, abs(float(best))))[0])


def heldout_mixture(q: torch.Tensor, groups: torch.Tensor, num_cells: int, grid: torch.Tensor | None = None,
                    folds: int = 5, seed: int = 0) -> dict:
    """Choose the uniform-mixture weight w by the log-likelihood of the mouse actions.

    ``q`` [N]: π(a_i|s_i), the policy's probability of each mouse action; ``groups`` [N]: episode ids.
    Returns {w (the maximiser over all N), loglik (its mean log-likelihood, in-sample), cv_loglik (mean over all
    transitions of the held-out log-likelihood, each fold scored with the w chosen on the other folds), fold_w,
    folds, w_at_upper_bound}; log-likelihoods in nats per step. Ties (within 1e-12, relative) go to the smallest w."""
    grid = mix_grid() if grid is None else grid.to(torch.float64)
    ll = mixture_loglik(q, grid, num_cells)  # [N, G]
    fold = episode_folds(groups, folds, seed)
    k = int(fold.max()) + 1
    held, fold_w = torch.empty(ll.shape[0], dtype=torch.float64), []
    for f in range(k):
        test = fold == f
        j = _argmax_first(ll[~test].mean(0))
        fold_w.append(float(grid[j]))
        held[test] = ll[test, j]
    j = _argmax_first(ll.mean(0))
    return {"w": float(grid[j]), "loglik": float(ll[:, j].mean()), "cv_loglik": float(held.mean()),
            "fold_w": fold_w, "folds": k, "w_at_upper_bound": bool(j == grid.numel() - 1)}


def heldout_kl(p_ref: torch.Tensor, p: torch.Tensor, actions: torch.Tensor, groups: torch.Tensor,
               grid: torch.Tensor | None = None, folds: int = 5, seed: int = 0) -> dict:
    """Primary: E_s[KL(π_ref(·|s) ‖ π_w*(·|s))] (nats), π_w* = (1 − w*) π + w*/F with w* chosen by the mouse
    actions' log-likelihood (``heldout_mixture``), reference unsmoothed. ``p_ref``, ``p`` [N, F] are the policies
    at the mouse states, ``actions`` [N] the mouse's cell actions, ``groups`` [N] its episodes. Returns
    ``heldout_mixture``'s dict plus ``kl``."""
    q = p.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    out = heldout_mixture(q, groups, p.shape[-1], grid, folds, seed)
    out["kl"] = float(kl(p_ref.to(torch.float64), mix_uniform(p.to(torch.float64), out["w"])).mean())
    return out


# ---------------------------------------------------------------------------------------------------------- CLI
def _row(name: str, layout: str, p_ref: torch.Tensor, p: torch.Tensor, actions, groups, smoothing: float,
         sensitivity, grid, folds: int, seed: int, definition: str) -> dict:
    row = {"agent": name, "layout": layout}
    if actions is not None:
        h = heldout_kl(p_ref, p, actions, groups, grid, folds, seed)
        row.update({"kl_heldout": h["kl"], "w": h["w"], "fold_w": h["fold_w"], "cv_loglik": h["cv_loglik"],
                    "loglik": h["loglik"], "w_at_upper_bound": h["w_at_upper_bound"]})
    row["kl_fixed"] = policy_kl(p_ref, p, smoothing)
    row["kl_fixed_sensitivity"] = {f"{e:g}": policy_kl(p_ref, p, float(e)) for e in sensitivity}
    row["marginal_kl_legacy"] = marginal_kl(p_ref, p, smoothing)
    row["marginal_kl_legacy_softmax"] = marginal_kl(p_ref, p, smoothing, softmax=True)
    row["kl_nats"] = row["kl_heldout"] if definition == "heldout" else row["kl_fixed"]
    return row


def kl_table(reference: str, agents, states=None, samples: int = 64, smoothing: float = 1e-3, seed: int = 0,
             device="cpu", definition: str = "heldout", sensitivity=SENSITIVITY, folds: int = 5,
             grid: torch.Tensor | None = None) -> tuple[list[dict], dict]:
    """Rows of KL(π_reference ‖ π_agent) for training run directories, over ``states`` (data paths; ``None``: the
    reference run's training data): {agent, experiment, run, layout, kl_nats (the ``definition``: "heldout" or
    "fixed"), kl_heldout, w, fold_w, cv_loglik, loglik, w_at_upper_bound, kl_fixed, kl_fixed_sensitivity,
    marginal_kl_legacy, marginal_kl_legacy_softmax}; the first row is the uniform policy (a baseline, ``run``
    None). Returns (rows, meta) with meta = {states, episodes, reference_categorical, reference_min_prob,
    reference_cv_loglik (in-sample), ...}. The held-out columns need states with the mouse's int cell actions."""
    import pathlib

    from replay.offline import build_offline_dataset
    from training.evaluate import load_agent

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
        exp = cfg.get("experiment_name", cfg["agent"]["name"])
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
                f"KL fixed ε | " + " | ".join(f"ε = {e}" for e in eps) + " |", "|---|---|---|---|---|" + "---|" * len(eps)]
        for k, v in multi.items():
            sens = " | ".join(ms([{"x": r["kl_fixed_sensitivity"][e]} for r in v], "x") for e in eps)
            out.append(f"| {k} | {len(v)} | {ms(v, 'kl_heldout')} | {ms(v, 'cv_loglik')} | {ms(v, 'kl_fixed')} | {sens} |")
    return "\n".join(out)


def main() -> None:
    import json
    import os
    import pathlib

    import hydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    os.environ.setdefault("RL_WARNINGS", "0")

    @hydra.main(version_base="1.3", config_path="../conf", config_name="policy_kl")
    def app(cfg) -> None:
        torch.set_num_threads(int(cfg.num_threads))
        agents = list(cfg.agents)
        if not agents:
            raise ValueError("pass agents=[<training run dir>, ...] to compare with the reference")
        states = OmegaConf.to_container(cfg.states) if cfg.states is not None else None
        sens = [float(e) for e in cfg.sensitivity]
        grid = mix_grid(float(cfg.mix.lo), float(cfg.mix.hi), int(cfg.mix.n))
        rows, meta = kl_table(cfg.reference, agents, states, int(cfg.samples), float(cfg.smoothing), int(cfg.seed),
                              cfg.device, str(cfg.definition), sens, int(cfg.folds), grid)
        out = pathlib.Path(HydraConfig.get().runtime.output_dir)
        (out / "kl.json").write_text(json.dumps({"reference": cfg.reference, "samples": cfg.samples, **meta,
                                                  "rows": rows}, indent=2))
        table = format_table(rows, cfg.reference, meta)
        (out / "kl.md").write_text(table + "\n")
        print(table)

    app()


if __name__ == "__main__":
    main()
