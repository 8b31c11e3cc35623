"""The seed-level statistics (:mod:`analysis.statistics`, read by :mod:`analysis.study`) on synthetic seeds: the interval's coverage, the exact
permutation test, the verdict's false-positive rate under no effect (measured by simulation), the power table, the
competence gate and the control flags."""
from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.statistics import (competence_gate, contrast, gate_threshold, permutation_p, seeds_needed, t_interval,
                                 verdict)
from analysis.study import analyse, summarize


@pytest.mark.parametrize("n", [3, 10])
def test_t_interval_covers_the_true_mean_95_percent_of_the_time(n):
    rng = np.random.default_rng(0)
    sims = 4000
    hits = 0
    for v in rng.normal(0.3, 0.1, (sims, n)):
        lo, hi = t_interval(v)["ci"]
        hits += lo <= 0.3 <= hi
    assert abs(hits / sims - 0.95) < 0.015   # binomial sd at 4000 sims: 0.0034
    assert t_interval([0.5])["ci"] is None and t_interval([])["n"] == 0   # one sample: no interval
    assert t_interval([0.0, 1.0], bounds=(0.0, 1.0))["ci"] == [0.0, 1.0]  # clipped to a share's range


def test_permutation_p_is_exact():
    assert permutation_p([1.0, 1.1, 1.2], [0.0, 0.1, 0.2]) == pytest.approx(2 / 20)   # C(6, 3) relabellings
    assert permutation_p([1, 1.1, 1.2, 1.3], [0, 0.1, 0.2, 0.3]) == pytest.approx(2 / 70)
    assert permutation_p([1, 2, 3], [1, 2, 3]) == 1.0
    # Monte-Carlo above max_exact: close to the exact value
    a, b = [0.5, 0.7, 0.9, 1.1], [0.4, 0.5, 0.6, 0.8]
    assert permutation_p(a, b, max_exact=10, n_random=20_000) == pytest.approx(permutation_p(a, b), abs=0.01)


@pytest.mark.parametrize("n", [3, 5])
def test_false_positive_rate_of_the_verdict_under_no_effect(n):
    """No effect, a competent baseline: 'reproduced' (p < 0.05 in the paper's direction) at most 5 % of the
    time; at 3 seeds per arm never (the smallest attainable p is 0.1)."""
    rng = np.random.default_rng(1)
    sims = 1000
    wins = sum(verdict(contrast(rng.normal(0, 1, n), rng.normal(0, 1, n)), +1, True) == "reproduced"
               for _ in range(sims))
    assert wins / sims <= 0.05
    if n == 3:
        assert wins == 0


def test_false_positive_rate_at_ten_seeds_per_arm():
    rng = np.random.default_rng(2)
    sims = 300
    p = [permutation_p(rng.normal(0, 1, 10), rng.normal(0, 1, 10), n_random=2000, seed=i) for i in range(sims)]
    assert np.mean(np.asarray(p) < 0.05) <= 0.05 + 2 * math.sqrt(0.05 * 0.95 / sims)


def test_contrast_and_verdict():
    c = contrast([1.0, 1.1, 1.2, 1.3], [0.0, 0.1, 0.2, 0.3], paper_effect=5.0)
    assert c["diff"] == pytest.approx(1.0) and c["ci"][0] > 0 and c["paper_excluded"] is True
    assert verdict(c, +1, True) == "reproduced" and verdict(c, -1, True) == "contradicted"
    assert verdict(c, +1, False) == "baseline not in the paper's regime"     # the gate comes first
    assert verdict(c, +1, None) == "baseline not in the paper's regime"
    flat = contrast([0.0, 1.0, 0.5], [0.4, 0.6, 0.5], paper_effect=0.1)
    assert flat["paper_excluded"] is False and verdict(flat, +1, True) == "inconclusive"
    far = contrast([0.0, 0.1, 0.05], [0.0, 0.1, 0.05], paper_effect=0.65)
    assert verdict(far, +1, True) == "paper's effect excluded"
    assert contrast([1.0], [0.0, 1.0])["ci"] is None


def test_seeds_needed():
    assert seeds_needed(1.0, 1.0, 1.0) == 17            # Cohen's d = 1: 17 per arm for 80 % power
    assert seeds_needed(0.0, 0.0, 0.3) == 4             # no spread: the permutation test's floor
    assert seeds_needed(1.0, 1.0, 0.0) is None and seeds_needed(1.0, 1.0, math.nan) is None
    assert seeds_needed(1.0, 1.0, 0.01) == 1001         # more than the cap


def test_competence_gate():
    assert competence_gate([0.2, 0.8, 0.75, 0.72], [30, 9, 8, 12])["passed"] is True
    assert competence_gate([0.8, 0.5, 0.6], [5, 6, 7])["passed"] is False      # success too low
    assert competence_gate([0.9, 0.9, 0.9], [12, 11, 20])["passed"] is False   # too slow
    assert competence_gate([0.1, 0.1, 0.1], None)["passed"] is False          # steps unknown, success decides
    assert competence_gate([0.9, 0.9, 0.9], None)["passed"] is None           # undecided


def test_competence_gate_anchored_on_the_straight_runner():
    straight = 0.60                                                   # the faithful arena's validation episodes
    assert gate_threshold(None) == 0.70 and gate_threshold(0.95) == 0.70 and gate_threshold(straight) == 0.50
    runner = competence_gate([straight] * 3, [6, 6, 6], straight)    # running straight passes its own arena's gate
    assert runner["passed"] is True and runner["passed_absolute"] is False and runner["needed"] == 0.50
    assert competence_gate([0.45, 0.5, 0.4], [6, 6, 6], straight)["passed"] is False    # puffed more than that
    assert competence_gate([0.0, 0.0, 0.0], [math.nan] * 3, straight)["passed"] is False  # never moving: no goal
    assert competence_gate([0.65, 0.65, 0.7], [14, 16, 12], straight)["passed"] is False  # a safe detour is slow
    assert competence_gate([0.65, 0.7, 0.6], [6, 6, 6], 0.95)["passed"] is False          # the cap: 0.70


def test_analyse_negative_control_power_and_flags():
    study = {"contrasts": [["vp_tdmpc2", "tdmpc2"]], "negative_control": ["tdmpc2_again", "tdmpc2"]}
    base = {"overlap_jaccard": [0.20, 0.22, 0.21, 0.19], "waiting": [0.0, 0.1, 0.0, 0.05],
            "success": [0.8, 0.9, 0.85, 0.8]}
    conds = {"tdmpc2": {"metrics": summarize(base)},
             "vp_tdmpc2": {"metrics": summarize({k: [x + 0.3 for x in v] for k, v in base.items()})},
             "tdmpc2_again": {"metrics": summarize({k: v[::-1] for k, v in base.items()})}}
    controls = {"still": {"metrics": summarize({"overlap_jaccard": [0.05], "waiting": [1.0], "success": [0.0]})}}
    mice = {"metrics": {"overlap_jaccard": {"mean": 1.0}, "waiting": {"mean": 1.0}, "success": {"mean": 1.0}}}
    out = analyse(study, conds, controls, mice, {"tdmpc2": {"passed": True}})
    by = {(c["a"], c["metric"]): c for c in out["contrasts"]}
    assert by[("vp_tdmpc2", "overlap_jaccard")]["verdict"] == "reproduced"
    assert by[("vp_tdmpc2", "overlap_jaccard")]["p_permutation"] == pytest.approx(2 / 70)
    assert by[("tdmpc2_again", "overlap_jaccard")]["verdict"].startswith("passes")
    assert out["flags"] == {"waiting": ["still"]}          # still waits like these mice; trained agents do not
    assert {r["metric"] for r in out["power"]} >= {"overlap_jaccard", "waiting", "success"}
    gated = analyse(study, conds, controls, mice, {"tdmpc2": {"passed": False}})
    assert {c.get("verdict") for c in gated["contrasts"] if c["a"] == "vp_tdmpc2" and "paper" in c} == {
        "baseline not in the paper's regime"}
