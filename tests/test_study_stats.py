"""The seed-level statistics (:mod:`analysis.statistics`, read by :mod:`analysis.study`) on synthetic seeds: the interval's coverage, the exact
permutation test, the verdict's false-positive rate under no effect (measured by simulation), the power table, the
competence gates (old and paired), the treatment's competence, Holm's adjustment, the spawn post-stratification
and the control flags; hand-computed cases where a formula is checked."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from analysis.spawn import post_stratified
from analysis.statistics import (NOT_COMPETENT, competence_gate, contrast, gate_threshold, holm, mcnemar,
                                 paired_interval, permutation_p, permutation_test, p_wording, pooled_sd,
                                 seeds_needed, straight_gate, t_interval, treatment_competence, verdict)
from analysis.study import analyse, competences, gate_rule, summarize, vs_straight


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
    assert verdict(c, +1, None).startswith("baseline's regime undecided")      # no per-episode outcomes
    assert verdict(c, +1, True, competent=False) == NOT_COMPETENT              # then the treatment's competence
    # the rule is the paired gate; a report without per-episode outcomes fails a baseline that fails the old,
    # looser gate and is undecided otherwise
    assert gate_rule({"paired": {"passed": False}, "passed": True}) is False
    assert gate_rule({"paired": None, "passed": False}) is False and gate_rule({"paired": None, "passed": True}) is None
    assert verdict(c, +1, True, untestable="untestable on 2 mouse episodes") == "untestable on 2 mouse episodes"
    assert verdict(c | {"p_holm": 0.2}, +1, True) == "paper's effect excluded"   # the Holm p decides, not the raw
    flat = contrast([0.0, 1.0, 0.5], [0.4, 0.6, 0.5], paper_effect=0.1)
    assert flat["paper_excluded"] is False and verdict(flat, +1, True) == "inconclusive"
    far = contrast([0.0, 0.1, 0.05], [0.0, 0.1, 0.05], paper_effect=0.65)
    assert verdict(far, +1, True) == "paper's effect excluded"
    assert contrast([1.0], [0.0, 1.0])["ci"] is None


def test_seeds_needed():
    assert seeds_needed(1.0, 1.0) == 17                 # Cohen's d = 1: 17 per arm for 80 % power
    assert seeds_needed(0.0, 0.3) == 4                  # no spread: the permutation test's floor
    assert seeds_needed(1.0, 0.0) is None and seeds_needed(1.0, math.nan) is None
    assert seeds_needed(math.nan, 1.0) is None          # spread not estimated: no row
    assert seeds_needed(1.0, 0.01) == 1001              # more than the cap


def test_pooled_sd_needs_three_seeds_per_arm():
    # hand: ((3 - 1) 1² + (5 - 1) 2²) / (3 + 5 - 2) = 18 / 6 = 3
    assert pooled_sd(1.0, 3, 2.0, 5) == pytest.approx(math.sqrt(3.0))
    assert math.isnan(pooled_sd(1.0, 2, 2.0, 5))        # 2 seeds: no spread, no power row (not sd = 0)
    # an arm without a spread (one seed): no pooled sd, no power row (treating it as 0 printed too few seeds)
    assert seeds_needed(pooled_sd(0.1, 10, math.nan, 1), 0.1) is None


def test_permutation_wording():
    t = permutation_test([1.0, 1.1, 1.2], [0.0, 0.1, 0.2])
    assert t["exact"] is True and t["n"] == 20 and p_wording(t["exact"], t["n"]) == "exact permutation p"
    rng = np.random.default_rng(0)
    mc = permutation_test(rng.normal(0, 1, 10), rng.normal(0, 1, 10))   # C(20, 10) = 184,756 > 50,000
    assert mc["exact"] is False and mc["n"] == 20_000
    assert p_wording(mc["exact"], mc["n"]) == "Monte-Carlo permutation p (20,000 relabellings)"
    c = contrast(rng.normal(0, 1, 10), rng.normal(0, 1, 10))
    assert c["p_exact"] is False and c["p_relabellings"] == 20_000


def test_holm_against_a_hand_computed_case():
    # sorted 0.01, 0.02, 0.03, 0.04 (m = 4): 4 · 0.01 = 0.04, 3 · 0.02 = 0.06, 2 · 0.03 = 0.06, 1 · 0.04 = 0.04 → the
    # running maximum 0.04, 0.06, 0.06, 0.06; returned in the input order; NaN stays outside the family
    assert holm([0.03, 0.01, math.nan, 0.04, 0.02])[:2] == pytest.approx([0.06, 0.04])
    out = holm([0.03, 0.01, math.nan, 0.04, 0.02])
    assert math.isnan(out[2]) and out[3] == pytest.approx(0.06) and out[4] == pytest.approx(0.06)
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])     # capped at 1
    assert holm([0.02]) == pytest.approx([0.02])             # a family of one: unchanged


def test_post_stratified_success_against_a_hand_computed_case():
    # 4 on-line episodes (1 success) and 6 off-line (6): raw 7/10 = 0.70; the arena has 38 % on-line spawns:
    # 0.38 · 1/4 + 0.62 · 6/6 = 0.095 + 0.62 = 0.715
    success = [1, 0, 0, 0, 1, 1, 1, 1, 1, 1]
    on_line = [1, 1, 1, 1, 0, 0, 0, 0, 0, 0]
    assert post_stratified(success, on_line, 0.38) == pytest.approx(0.715)
    assert post_stratified(success, on_line, 0.4) == pytest.approx(0.70)    # the set's own share: the raw mean
    assert math.isnan(post_stratified([1, 1], [0, 0], 0.38))                # a weighted stratum without episodes
    assert post_stratified([1, 1], [0, 0], 0.0) == 1.0


def test_mcnemar_and_the_paired_gate_against_a_hand_computed_case():
    # 10 shared episodes; the straight runner succeeds on 8. Seed A loses episodes 0, 1 and wins 8: 1 win, 2 losses;
    # exact McNemar p = 2 · P(X ≤ 1 | n = 3, 1/2) = 2 · 4/8 = 1
    straight = [1, 1, 1, 1, 1, 1, 1, 1, 0, 0]
    a = [0, 0, 1, 1, 1, 1, 1, 1, 1, 0]
    assert mcnemar(a, straight) == {"wins": 1, "losses": 2, "p": pytest.approx(1.0)}
    # 15 losses and 2 wins (paper_regime's TD-MPC2 seed 1): 2 · P(X ≤ 2 | 17) = 2 · 154 / 131072 = 0.00235
    lose = [0] * 15 + [1] * 2 + [1] * 3
    ref = [1] * 15 + [0] * 2 + [1] * 3
    assert mcnemar(lose, ref)["p"] == pytest.approx(2 * (1 + 17 + 136) / 2 ** 17)
    # paired difference per episode (seeds averaged): seed A alone: d = a − straight = [-1,-1,0,0,0,0,0,0,1,0],
    # mean -0.1, sd = sqrt((2 · 0.9² + 7 · 0.1² + 1.1²) / 9) = sqrt(2.9 / 9); one-sided 95 %: t(0.95, 9) = 1.8331
    sd = math.sqrt(2.9 / 9)
    ci = paired_interval(a, straight, level=0.95, sides=1)
    assert ci["diff"] == pytest.approx(-0.1) and ci["sd"] == pytest.approx(sd)
    assert ci["lo"] == pytest.approx(-0.1 - 1.8331129 * sd / math.sqrt(10), abs=1e-6) and ci["hi"] == math.inf
    g = straight_gate([a], straight, [6, 7, 6, 6, 8, 6, 7])
    assert g["lower"] == pytest.approx(-0.4290, abs=1e-4) and g["passed"] is False      # < -0.05
    assert g["mcnemar"][0]["losses"] == 2 and g["median_steps"] == 6.0
    # the straight runner itself (and an agent equal to it on every episode) passes; a slow one fails on steps
    assert straight_gate([straight, straight], straight, [6] * 16)["passed"] is True
    assert straight_gate([straight], straight, [12] * 8)["passed"] is False
    assert straight_gate([straight], straight, [])["passed"] is False          # never reaches the goal


def test_the_paired_gate_fails_a_baseline_that_loses_to_the_straight_runner_by_luck_or_not():
    """The old anchor could pass a baseline 9 points below a straight runner on the same episodes: the paired gate
    fails one that is 10 points below on 100 episodes, two seeds."""
    rng = np.random.default_rng(3)
    straight = (rng.random(100) < 0.65).astype(int)
    worse = np.stack([np.where(rng.random(100) < 0.15, 0, straight) for _ in range(2)])
    assert straight_gate(worse, straight, [7] * 100)["passed"] is False
    same = np.stack([straight, straight])
    assert straight_gate(same, straight, [7] * 100)["passed"] is True


def test_a_stalling_treatment_is_not_competent():
    """A treatment that waits instead of running (goal 35 % vs the baseline's 85 % on the same 100 episodes, the
    CPU preset's VP) gets "not competent"; one within a few points of the baseline is competent."""
    rng = np.random.default_rng(4)
    base = (rng.random((2, 100)) < 0.85).astype(int)
    stall = (rng.random((2, 100)) < 0.35).astype(int)
    out = treatment_competence(stall, base)
    assert out["competent"] is False and out["ci"][1] < -0.10
    assert treatment_competence(base[::-1], base)["competent"] is True
    # hand: 10 episodes, the treatment misses 1 that the baseline reaches: d = [0] * 9 + [-1], mean -0.1,
    # sd = sqrt((9 · 0.1² + 0.9²) / 9) = sqrt(0.1); lower bound -0.1 - t(0.975, 9) · sd / √10 = -0.326: not competent
    t = [[1] * 9 + [0]]
    b = [[1] * 10]
    sd = math.sqrt(((1 - 0.1) ** 2 + 9 * 0.1 ** 2) / 9)
    lo = -0.1 - 2.2621572 * sd / math.sqrt(10)
    out = treatment_competence(t, b)
    assert out["ci"][0] == pytest.approx(lo, abs=1e-6) and lo == pytest.approx(-0.3262, abs=1e-4)
    assert out["competent"] is False
    # the study's verdicts: a stalling arm's waiting is "not competent", never "reproduced"
    study = {"contrasts": [["vp_tdmpc2", "tdmpc2"]]}
    base_v = {"waiting": [0.0, 0.05, 0.02, 0.01], "puffs": [0.3, 0.35, 0.32, 0.31]}
    conds = {"tdmpc2": {"metrics": summarize(base_v)},
             "vp_tdmpc2": {"metrics": summarize({"waiting": [0.6, 0.7, 0.65, 0.66], "puffs": [0.3, 0.32, 0.33, 0.3]})}}
    mice = {"metrics": {}}
    out = analyse(study, conds, {}, mice, {"tdmpc2": {"paired": {"passed": True}}},
                  {"vp_tdmpc2 − tdmpc2": {"competent": False}})
    by = {c["metric"]: c for c in out["contrasts"]}
    assert by["waiting"]["verdict"] == NOT_COMPETENT
    assert by["puffs"]["verdict"] != NOT_COMPETENT          # fewer puffs does not need a competent treatment


def test_a_pilot_keeps_its_decision_when_more_seeds_change_the_arms_competence():
    """The pilot (the treatment's first seeds) is judged on its own seeds: it decided whether the arm was spent,
    and later seeds that make the whole arm not competent change the arm's verdict, not the pilot's decision."""
    spawn = list(range(100))
    def arm(goals):              # seed -> 100 episodes' goal flags, every arm on the same spawns
        return {"seeds": sorted(goals), "episodes": {str(s): {"goal": g, "spawn_cell": spawn} for s, g in goals.items()}}
    base = arm({s: [1] * 100 for s in range(4)})
    good, bad = [1] * 96 + [0] * 4, [1] * 70 + [0] * 30
    study = {"contrasts": [["vp", "base"]], "pilot": {"vp": [0, 1]}}
    out = competences(study, {"base": base, "vp": arm({0: good})})["vp − base"]
    assert out["competent"] is None and out["state"].startswith("pilot in progress")
    out = competences(study, {"base": base, "vp": arm({0: good, 1: good})})["vp − base"]
    assert out["competent"] is True and out["pilot_competence"]["ci"] == out["ci"]
    json.dumps(out)                                          # summary.json: no reference cycle
    assert out["state"] == "pilot (seeds 0, 1) passed the competence check: the arm is trained as planned"
    out = competences(study, {"base": base, "vp": arm({0: good, 1: good, 2: bad, 3: bad})})["vp − base"]
    assert out["competent"] is False and out["pilot_competence"]["competent"] is True
    assert out["state"].startswith("pilot (seeds 0, 1) passed the competence check, goal rate -4.0 pts [")
    out = competences(study, {"base": base, "vp": arm({0: bad, 1: bad})})["vp − base"]
    assert out["competent"] is False and "failed" in out["state"] and "still trained at the paper's α" in out["state"]


def test_a_simulated_null_study_keeps_its_family_wise_error_rate():
    """No effect anywhere, a passing baseline, a competent treatment: over 1,000 simulated studies of 10 vs 10
    seeds with the study's 4 primary claims, the share of studies with any "reproduced" or "contradicted" verdict
    (Holm-adjusted) is ≤ 5 % (plus 2 binomial sd); without Holm it would be ≈ 1 − 0.95⁴ ≈ 19 %. Vectorised: the
    relabellings are drawn once and shared by every simulated test (a valid Monte-Carlo permutation test each)."""
    rng = np.random.default_rng(5)
    sims, claims, n, draws = 1000, 4, 10, 2000
    a, b = rng.normal(0, 1, (sims, claims, n)), rng.normal(0, 1, (sims, claims, n))
    pooled = np.concatenate([a, b], -1)                                       # [S, C, 2n]
    masks = np.argsort(rng.random((draws, 2 * n)), 1) < n                     # [D, 2n]: the relabellings
    obs = np.abs(a.mean(-1) - b.mean(-1))                                     # [S, C]
    diffs = np.abs(pooled @ (masks / n - ~masks / n).T)                       # [S, C, D]
    p = ((diffs >= obs[..., None] - 1e-12).sum(-1) + 1) / (draws + 1)
    adjusted = np.array([holm(row) for row in p])
    fwer, raw = np.mean((adjusted < 0.05).any(1)), np.mean((p < 0.05).any(1))
    assert fwer <= 0.05 + 2 * math.sqrt(0.05 * 0.95 / sims)
    assert raw > 0.12                                                         # the family without Holm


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


def test_analyse_primaries_holm_null_spread_power_and_flags():
    study = {"contrasts": [["vp_tdmpc2", "tdmpc2"]], "negative_control": ["tdmpc2_again", "tdmpc2"]}
    base = {"overlap_jaccard": [0.20, 0.22, 0.21, 0.19, 0.2], "waiting": [0.0, 0.1, 0.0, 0.05, 0.02],
            "success": [0.8, 0.9, 0.85, 0.8, 0.82]}
    conds = {"tdmpc2": {"metrics": summarize(base)},
             "vp_tdmpc2": {"metrics": summarize({k: [x + 0.3 for x in v] for k, v in base.items()})},
             "tdmpc2_again": {"metrics": summarize({k: v[::-1] for k, v in base.items()})}}
    controls = {"still": {"metrics": summarize({"overlap_jaccard": [0.05], "waiting": [1.0], "success": [0.0]})},
                "random": {"metrics": summarize({"overlap_jaccard": [0.21], "success": [0.05]})}}
    mice = {"metrics": {"overlap_jaccard": {"mean": 1.0}, "waiting": {"mean": 1.0}, "success": {"mean": 1.0}},
            "n_episodes": 500, "ceiling": {"n": 5, "jaccard": 0.95}}
    competent = {"vp_tdmpc2 − tdmpc2": {"competent": True}}
    out = analyse(study, conds, controls, mice, {"tdmpc2": {"paired": {"passed": True}}}, competent)
    by = {(c["a"], c["metric"]): c for c in out["contrasts"]}
    ov = by[("vp_tdmpc2", "overlap_jaccard")]
    # 5 vs 5 fully separated seeds: exact p = 2 / C(10, 5) = 2 / 252; two primaries (overlap, waiting): Holm × 2
    assert ov["primary"] and ov["p_permutation"] == pytest.approx(2 / 252) and ov["p_holm"] == pytest.approx(4 / 252)
    assert ov["verdict"] == "reproduced" and by[("vp_tdmpc2", "waiting")]["verdict"] == "reproduced"
    assert not by[("vp_tdmpc2", "success")]["primary"] and "verdict" not in by[("vp_tdmpc2", "success")]
    # the negative control is the null spread beside each row, never a pass/fail
    assert by[("tdmpc2_again", "overlap_jaccard")]["verdict"] == "null spread (descriptive)"
    assert ov["null"]["diff"] == pytest.approx(0.0) and ov["outside_null"] is True
    assert out["flags"] == {"waiting": ["still"]}          # still waits like these mice; trained agents do not
    # random overlaps the mice more than the baseline (0.21 vs 0.204), not more than vp_tdmpc2: flagged for the baseline
    assert out["flags_baseline"]["overlap_jaccard"] == {"tdmpc2": ["random"]}
    assert {r["metric"] for r in out["power"]} >= {"overlap_jaccard", "waiting", "success"}
    assert all(math.isfinite(r["sd_pooled"]) for r in out["power"])
    gated = analyse(study, conds, controls, mice, {"tdmpc2": {"paired": {"passed": False}}}, competent)
    assert {c.get("verdict") for c in gated["contrasts"] if c["a"] == "vp_tdmpc2" and c["primary"]} == {
        "baseline not in the paper's regime"}
    # a reference whose mice overlap each other below the paper's 86.1 %: overlap untestable, never "excluded"
    thin = mice | {"n_episodes": 2, "ceiling": {"n": 1, "jaccard": 0.151}}
    ov = {c["metric"]: c for c in analyse(study, conds, controls, thin, {"tdmpc2": {"paired": {"passed": True}}},
                                          competent)["contrasts"] if c["a"] == "vp_tdmpc2"}["overlap_jaccard"]
    assert ov["verdict"].startswith("untestable on a reference of 2 mouse episodes")
    # fewer than 3 seeds in an arm: no power row
    few = {k: {"metrics": summarize({m: v["per_seed"][:2] for m, v in c["metrics"].items()})} for k, c in conds.items()}
    assert analyse(study, few, controls, mice, {"tdmpc2": {"paired": {"passed": True}}}, competent)["power"] == []


def test_every_arm_against_the_straight_runner_on_shared_episodes():
    cells = [124, 135, 140, 145]
    straight = {"12345": {"success": [1, 1, 0, 0], "spawn_cell": cells}}
    conds = {"tisb": {"episodes": {"0": {"success": [1, 1, 1, 1], "spawn_cell": cells}}},
             "other_set": {"episodes": {"0": {"success": [1, 1, 1, 1], "spawn_cell": cells[::-1]}}}}
    out = vs_straight(conds, straight)
    assert out == {"tisb": [{"seed": 0, "wins": 2, "losses": 0, "p": pytest.approx(0.5)}]}   # 2 · (1/2)²


def test_hardware_per_run_warns_when_arms_trained_on_different_kinds():
    from analysis.study import hardware_table

    def note(tab):
        return hardware_table({"conditions": tab})[0][1]

    zen3 = "not recorded in summary.json; commit a: a 2-core AMD EPYC Zen 3"
    same = {"tdmpc2": {"hardware": {"0": zen3 + " (family 25 model 1, AVX2)"}}, "tisb": {"hardware": {"0": zen3}}}
    assert "predate the record" in note(same) and "Warning" not in note(same)      # one machine by the notes
    mixed = same | {"vp": {"hardware": {"0": "not recorded in summary.json; commit b: a 2-core AMD EPYC Zen 1"}}}
    assert "by their commit notes these runs trained on different machines" in note(mixed)
    rec = {"tdmpc2": {"hardware": {"0": "AMD EPYC 7B13 (avx2, fma)"}}, "vp": {"hardware": {"0": "Intel Xeon (avx2)"}}}
    assert "the arms trained on different kinds of hardware" in note(rec) and "predate" not in note(rec)
