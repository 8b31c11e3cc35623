"""Seed-level statistics of a study (the seed is the unit; docs/ANALYSIS.md §Statistics): t-intervals, exact
permutation tests, contrasts with the paper's effect size, verdicts, power and the competence gate. Pure functions
of arrays of per-seed values, used by :mod:`analysis.study` and :mod:`analysis.report`."""
from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import stats

ALPHA = 0.05
#: the paper's regime for plain TD-MPC2 (docs/ANALYSIS.md §Statistics, the competence gate): over its last 3
#: evaluations, success ≥ min(0.70, the straight runner's success on the same episodes − 0.10) and median steps to
#: the goal ≤ 10. 0.70 is the paper's ≈ 80 % less the 0.10 tolerance; the straight-runner anchor applies where
#: running straight cannot earn the paper's figure (the faithful arena: 0.60 on the validation episodes)
GATE = {"success": 0.70, "margin": 0.10, "steps": 10.0, "evals": 3}


def _finite(values) -> np.ndarray:
    return np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)


def t_interval(values, level: float = 0.95, bounds: tuple[float, float] = (-math.inf, math.inf)) -> dict:
    """{"mean", "ci" ([lo, hi] or None for fewer than 2 values), "n", "sd"} over the finite ``values`` (seeds):
    the Student-t interval mean ± t · sd / √n, clipped to the quantity's ``bounds`` (a share's [0, 1]; clipping
    cannot exclude the true mean, so coverage is unchanged)."""
    v = _finite(values)
    if v.size == 0:
        return {"mean": math.nan, "ci": None, "n": 0, "sd": math.nan}
    if v.size == 1:
        return {"mean": float(v[0]), "ci": None, "n": 1, "sd": math.nan}
    sd = float(v.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1)) * sd / math.sqrt(v.size)
    lo, hi = max(float(v.mean() - half), bounds[0]), min(float(v.mean() + half), bounds[1])
    return {"mean": float(v.mean()), "ci": [lo, hi], "n": int(v.size), "sd": sd}


def permutation_p(a, b, max_exact: int = 50_000, n_random: int = 20_000, seed: int = 0) -> float:
    """Two-sided permutation p of the difference of means of ``a`` and ``b``: the share of relabellings of the
    pooled values whose |difference| is at least the observed one, over every relabelling (exact) when there are
    at most ``max_exact``, else over ``n_random`` random ones with the observed labelling counted
    ((k + 1) / (m + 1))."""
    a, b = _finite(a), _finite(b)
    pooled = np.concatenate([a, b])
    na, n = a.size, pooled.size
    obs = abs(a.mean() - b.mean())
    if math.comb(n, na) <= max_exact:
        idx = np.asarray(list(itertools.combinations(range(n), na)))
        mask = np.zeros((len(idx), n), dtype=bool)
        np.put_along_axis(mask, idx, True, axis=1)
        exact = True
    else:
        rng = np.random.default_rng(seed)
        mask = rng.random((n_random, n)).argsort(1) < na
        exact = False
    sa = (mask * pooled).sum(1) / na
    sb = (~mask * pooled).sum(1) / (n - na)
    hits = int((np.abs(sa - sb) >= obs - 1e-12).sum())
    return hits / len(mask) if exact else (hits + 1) / (len(mask) + 1)


def contrast(a, b, paper_effect: float | None = None, level: float = 0.95) -> dict:
    """a − b over seed values: {"diff", "ci" (Welch t-interval), "p_permutation", "n", "paper_effect",
    "paper_excluded" (the paper's effect outside the interval; None without an interval or a paper effect)}."""
    a, b = _finite(a), _finite(b)
    out = {"diff": float(a.mean() - b.mean()) if a.size and b.size else math.nan, "ci": None,
           "p_permutation": math.nan, "n": [int(a.size), int(b.size)], "paper_effect": paper_effect,
           "paper_excluded": None}
    if a.size < 2 or b.size < 2:
        return out
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se > 0:
        df = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
        half = float(stats.t.ppf(0.5 + level / 2, df)) * se
    else:
        half = 0.0
    out["ci"] = [out["diff"] - half, out["diff"] + half]
    out["p_permutation"] = permutation_p(a, b)
    if paper_effect is not None:
        out["paper_excluded"] = bool(not (out["ci"][0] <= paper_effect <= out["ci"][1]))
    return out


def verdict(c: dict, sign: int, gate_passed: bool | None) -> str:
    """The verdict on a paper claim (module docstring); ``gate_passed``: the baseline's competence gate."""
    if gate_passed is not True:
        return "baseline not in the paper's regime"
    p, d = c["p_permutation"], c["diff"]
    if math.isfinite(p) and p < ALPHA and d * sign > 0:
        return "reproduced"
    if math.isfinite(p) and p < ALPHA and d * sign < 0:
        return "contradicted"
    if c.get("paper_excluded"):
        return "paper's effect excluded"
    return "inconclusive"


def seeds_needed(sd_a: float, sd_b: float, effect: float, power: float = 0.8, alpha: float = ALPHA,
                 max_n: int = 1000) -> int | None:
    """Seeds per arm for ``power`` of a two-sided two-sample t-test at ``alpha`` to detect ``effect`` with the
    given between-seed standard deviations (at least 4: the fewest per arm at which an exact permutation test can
    reach p < 0.05). None if the effect is 0 or undefined; ``max_n + 1`` means "more than max_n"."""
    if effect is None or not math.isfinite(effect) or effect == 0:
        return None
    sd = math.sqrt((np.nan_to_num(sd_a) ** 2 + np.nan_to_num(sd_b) ** 2) / 2)
    if sd == 0:
        return 4
    for n in range(4, max_n + 1):
        df = 2 * n - 2
        ncp = abs(effect) / (sd * math.sqrt(2 / n))
        crit = stats.t.ppf(1 - alpha / 2, df)
        if stats.nct.sf(crit, df, ncp) + stats.nct.cdf(-crit, df, ncp) >= power:
            return n
    return max_n + 1


def gate_threshold(straight: float | None) -> float:
    """The success the gate asks for: ``GATE["success"]`` (0.70), or ``straight − GATE["margin"]`` where that is
    lower (``straight``: the straight-to-goal control's success on the baseline's validation episodes)."""
    if straight is None or not math.isfinite(straight):
        return GATE["success"]
    return min(GATE["success"], straight - GATE["margin"])


def competence_gate(success: list[float], steps: list[float] | None, straight: float | None = None) -> dict:
    """The paper's regime: the baseline's success (mean over seeds, per evaluation) averaged over its last
    ``GATE["evals"]`` evaluations ≥ :func:`gate_threshold` and the median of their steps to the goal (mean over
    seeds) ≤ 10. ``passed`` is None only when neither part can decide (missing data); ``passed_absolute`` is the
    same gate at the fixed 0.70 (the rule before the straight-runner anchor), reported beside it."""
    k = GATE["evals"]
    s = float(np.mean(success[-k:])) if success else math.nan
    st = [x for x in (steps or [])[-k:] if x is not None and math.isfinite(x)]
    med = float(np.median(st)) if st else math.nan
    ok_t = None if not math.isfinite(med) else med <= GATE["steps"]

    def decide(needed):
        ok_s = None if not math.isfinite(s) else s >= needed
        return False if (ok_s is False or ok_t is False) else (True if (ok_s and ok_t) else None)
    needed = gate_threshold(straight)
    return {"success": s, "median_steps": med, "evals": min(k, len(success)), "needed": needed,
            "straight": straight, "passed": decide(needed), "passed_absolute": decide(GATE["success"])}


def iqm_curve(per_seed: list[dict[int, float]], n_resamples: int = 2000, seed: int = 0) -> dict:
    """Interquartile mean over seeds at each evaluation step, with a 95 % bootstrap CI over seeds
    (``scipy.stats.trim_mean(·, 0.25)``; with < 4 seeds nothing is trimmed and it is the mean)."""
    steps = sorted(set.intersection(*(set(d) for d in per_seed))) if per_seed else []
    rng = np.random.default_rng(seed)
    out = {"step": steps, "iqm": [], "lo": [], "hi": []}
    for s in steps:
        v = np.asarray([d[s] for d in per_seed], dtype=np.float64)
        out["iqm"].append(float(stats.trim_mean(v, 0.25)))
        boots = stats.trim_mean(v[rng.integers(0, v.size, (n_resamples, v.size))], 0.25, axis=1)
        out["lo"].append(float(np.quantile(boots, 0.025)))
        out["hi"].append(float(np.quantile(boots, 0.975)))
    return out
