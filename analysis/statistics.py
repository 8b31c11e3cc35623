"""Seed-level statistics of a study (the seed is the unit; docs/ANALYSIS.md §Statistics): t-intervals, permutation
tests (exact or Monte-Carlo, and saying which), contrasts with the paper's effect size, Holm's adjustment of the
primary tests, verdicts, power at the pooled spread; and the episode-paired tests over shared evaluation episodes:
the competence gate against the straight runner (with McNemar per seed) and the treatment's competence. Pure
functions of arrays, used by :mod:`analysis.study` and :mod:`analysis.report`."""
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
#: the paired gate (the rule that replaced the anchored one): over the baseline's seeds and the reported evaluation
#: episodes, success ≥ the straight runner's on the same episodes − 0.05 with one-sided 95 % confidence, median
#: steps ≤ 10
PAIRED_GATE = {"margin": 0.05, "level": 0.95, "steps": 10.0}
#: the treatment's goal rate may be at most this far below the baseline's (lower end of the paired 95 % interval)
COMPETENCE = 0.10
#: fewest seeds per arm for a power row: below it the between-seed spread is not estimated
MIN_POWER_SEEDS = 3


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


def permutation_test(a, b, max_exact: int = 50_000, n_random: int = 20_000, seed: int = 0) -> dict:
    """Two-sided permutation test of the difference of means of ``a`` and ``b``: {"p", "exact", "n"}. p is the
    share of relabellings of the pooled values whose |difference| is at least the observed one, over every
    relabelling (``exact``) when there are at most ``max_exact``, else over ``n_random`` random ones with the
    observed labelling counted ((k + 1) / (m + 1): a Monte-Carlo p); ``n``: the relabellings used."""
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
    return {"p": hits / len(mask) if exact else (hits + 1) / (len(mask) + 1), "exact": exact, "n": int(len(mask))}


def permutation_p(a, b, max_exact: int = 50_000, n_random: int = 20_000, seed: int = 0) -> float:
    """The p of :func:`permutation_test`."""
    return permutation_test(a, b, max_exact, n_random, seed)["p"]


def p_wording(exact: bool | None, n: int | None) -> str:
    """How a permutation p is named in a report: "exact permutation p" or "Monte-Carlo permutation p (n
    relabellings)"."""
    return "exact permutation p" if exact else f"Monte-Carlo permutation p ({n:,} relabellings)"


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values (NaN kept out of the family and returned as NaN): the
    i-th smallest of m is multiplied by m − i + 1, made monotone and capped at 1; rejecting where the adjusted p
    < α keeps the family-wise error rate ≤ α."""
    p = np.asarray(pvalues, dtype=np.float64)
    ok = np.flatnonzero(np.isfinite(p))
    out = np.full(p.shape, math.nan)
    order = ok[np.argsort(p[ok], kind="stable")]
    m, running = len(order), 0.0
    for i, j in enumerate(order):
        running = max(running, min(1.0, (m - i) * p[j]))
        out[j] = running
    return out.tolist()


def mcnemar(a, b) -> dict:
    """Paired binary outcomes of the same episodes (``a``, ``b``: [E] 0/1): {"wins" (a succeeds, b fails),
    "losses" (a fails, b succeeds), "p"}: the exact two-sided McNemar p, 2 · P(X ≤ min(wins, losses)) for X ~
    Binomial(wins + losses, 1/2), capped at 1 (1 without discordant episodes)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    wins, losses = int((a & ~b).sum()), int((~a & b).sum())
    n = wins + losses
    p = 1.0 if n == 0 else min(1.0, 2 * float(stats.binom.cdf(min(wins, losses), n, 0.5)))
    return {"wins": wins, "losses": losses, "p": p}


def paired_interval(a, b, level: float = 0.95, sides: int = 2) -> dict:
    """a − b paired over shared episodes: ``a``, ``b``: [seeds, E] (or [E]) per-episode outcomes of two arms on the
    same E episodes; each arm is averaged over its seeds per episode and the episode is the unit. {"diff", "lo",
    "hi", "n_episodes", "sd"}: the mean difference and its t-interval over episodes (``sides=1``: the one-sided
    lower bound at ``level``, "hi" = +inf)."""
    da = np.atleast_2d(np.asarray(a, dtype=np.float64)).mean(0)
    db = np.atleast_2d(np.asarray(b, dtype=np.float64)).mean(0)
    d = da - db
    e = d.size
    sd = float(d.std(ddof=1)) if e > 1 else math.nan
    q = level if sides == 1 else 0.5 + level / 2
    half = float(stats.t.ppf(q, e - 1)) * sd / math.sqrt(e) if e > 1 else math.inf
    half = 0.0 if sd == 0 else half
    return {"diff": float(d.mean()), "lo": float(d.mean() - half), "hi": math.inf if sides == 1 else
            float(d.mean() + half), "n_episodes": int(e), "sd": sd}


def straight_gate(agent, straight, steps_to_goal) -> dict:
    """The paired gate of a baseline against the straight runner on the same episodes (docs/ANALYSIS.md
    §Statistics): ``agent`` [seeds, E] per-episode success (goal without a puff), ``straight`` [E] the straight
    runner's on the same episodes, ``steps_to_goal``: the agent's steps to the goal over its goal-reaching
    episodes (every seed). Passes when the one-sided 95 % lower bound of agent − straight (episodes the unit, seeds
    averaged per episode) is ≥ −``PAIRED_GATE["margin"]`` and the median steps to the goal ≤
    ``PAIRED_GATE["steps"]``; per seed, the McNemar table of its wins and losses against the straight runner."""
    agent = np.atleast_2d(np.asarray(agent, dtype=np.float64))
    ci = paired_interval(agent, straight, level=PAIRED_GATE["level"], sides=1)
    st = [float(x) for x in steps_to_goal if x is not None and math.isfinite(x)]
    med = float(np.median(st)) if st else math.nan
    ok_s = ci["lo"] >= -PAIRED_GATE["margin"]
    ok_t = math.isfinite(med) and med <= PAIRED_GATE["steps"]
    return {"success": float(agent.mean()), "straight": float(np.mean(straight)), "diff": ci["diff"],
            "lower": ci["lo"], "needed_lower": -PAIRED_GATE["margin"], "median_steps": med,
            "n_episodes": ci["n_episodes"], "n_seeds": int(agent.shape[0]), "passed": bool(ok_s and ok_t),
            "mcnemar": [mcnemar(row, straight) for row in agent]}


def treatment_competence(treatment, baseline) -> dict:
    """Whether the treatment arm reaches the goal about as often as the baseline (docs/ANALYSIS.md §Statistics):
    ``treatment``, ``baseline``: [seeds, E] per-episode goal reached (puffs allowed) on the same E episodes.
    Competent when the lower end of the 95 % paired interval of treatment − baseline is ≥ −``COMPETENCE``;
    a treatment that reaches the goal more often is competent."""
    ci = paired_interval(treatment, baseline)
    return {"treatment": float(np.mean(treatment)), "baseline": float(np.mean(baseline)), "diff": ci["diff"],
            "ci": [ci["lo"], ci["hi"]], "n_episodes": ci["n_episodes"], "paired": True,
            "competent": bool(ci["lo"] >= -COMPETENCE)}


def contrast(a, b, paper_effect: float | None = None, level: float = 0.95) -> dict:
    """a − b over seed values: {"diff", "ci" (Welch t-interval), "p_permutation" (:func:`permutation_test`;
    "p_exact", "p_relabellings"), "n", "paper_effect",
    "paper_excluded" (the paper's effect outside the interval; None without an interval or a paper effect)}."""
    a, b = _finite(a), _finite(b)
    out = {"diff": float(a.mean() - b.mean()) if a.size and b.size else math.nan, "ci": None,
           "p_permutation": math.nan, "p_exact": None, "p_relabellings": None, "n": [int(a.size), int(b.size)],
           "paper_effect": paper_effect, "paper_excluded": None}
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
    test = permutation_test(a, b)
    out |= {"p_permutation": test["p"], "p_exact": test["exact"], "p_relabellings": test["n"]}
    if paper_effect is not None:
        out["paper_excluded"] = bool(not (out["ci"][0] <= paper_effect <= out["ci"][1]))
    return out


#: the verdict of a claim on waiting, length or overlap when the treatment does not reach the goal as the baseline
NOT_COMPETENT = "treatment not competent: its waiting and length measure failure, not caution"


def verdict(c: dict, sign: int, gate_passed: bool | None, competent: bool | None = True,
            untestable: str | None = None) -> str:
    """The verdict on a paper claim (module docstring of :mod:`analysis.study`): the baseline's gate
    (``gate_passed``) first, then the treatment's competence (``competent``), then whether the reference can test
    the claim (``untestable``: the verdict's text when it cannot), then the claim's Holm-adjusted p (``p_holm``,
    else ``p_permutation``) at α."""
    if gate_passed is None:
        return "baseline's regime undecided (the paired gate needs per-episode outcomes)"
    if gate_passed is not True:
        return "baseline not in the paper's regime"
    if competent is None:
        return "treatment competence undecided"
    if competent is False:
        return NOT_COMPETENT
    if untestable:
        return untestable
    p, d = c.get("p_holm", c["p_permutation"]), c["diff"]
    if math.isfinite(p) and p < ALPHA and d * sign > 0:
        return "reproduced"
    if math.isfinite(p) and p < ALPHA and d * sign < 0:
        return "contradicted"
    if c.get("paper_excluded"):
        return "paper's effect excluded"
    return "inconclusive"


def pooled_sd(sd_a: float, n_a: int, sd_b: float, n_b: int) -> float:
    """The pooled between-seed standard deviation √(((n_a − 1) sd_a² + (n_b − 1) sd_b²) / (n_a + n_b − 2));
    NaN when either arm has fewer than :data:`MIN_POWER_SEEDS` seeds (its spread is not estimated)."""
    if min(n_a, n_b) < MIN_POWER_SEEDS or not (math.isfinite(sd_a) and math.isfinite(sd_b)):
        return math.nan
    return math.sqrt(((n_a - 1) * sd_a ** 2 + (n_b - 1) * sd_b ** 2) / (n_a + n_b - 2))


def seeds_needed(sd: float, effect: float, power: float = 0.8, alpha: float = ALPHA,
                 max_n: int = 1000) -> int | None:
    """Seeds per arm for ``power`` of a two-sided two-sample t-test at ``alpha`` to detect ``effect`` with the
    pooled between-seed standard deviation ``sd`` (:func:`pooled_sd`; at least 4: the fewest per arm at which an
    exact permutation test can reach p < 0.05). None if the effect is 0 or either is undefined;
    ``max_n + 1`` means "more than max_n"."""
    if effect is None or not math.isfinite(effect) or effect == 0 or not math.isfinite(sd):
        return None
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
