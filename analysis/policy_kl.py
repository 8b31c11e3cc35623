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

The table over training runs (loading their agents) is the app :mod:`training.policy_kl`::

    python -m training.policy_kl reference=<iql run dir> agents=[<run dir>,<run dir>,...]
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
