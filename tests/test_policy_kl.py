"""analysis.policy_kl: the KL between cell-action policies; training.policy_kl: its table over training runs."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest
import torch

from analysis.policy_kl import (actions_to_cells, cell_distribution, counts_to_probs, episode_folds, heldout_kl,
                                heldout_mixture, kl, marginal_kl, mix_grid, mix_uniform, policy_kl, smooth, to_layout)
from cellworld.world import World

WORLD = World.load("21_05")


def test_kl_matches_a_hand_computed_value():
    p = torch.tensor([[0.5, 0.5, 0.0]], dtype=torch.float64)
    q = torch.tensor([[0.25, 0.25, 0.5]], dtype=torch.float64)
    assert kl(p, q).item() == pytest.approx(math.log(2))  # 0.5·ln 2 + 0.5·ln 2 (+ 0 · ln 0)
    assert policy_kl(p, q, smoothing=0.0) == pytest.approx(math.log(2))
    # with smoothing ε: (p + ε) / (1 + 3ε)
    eps = 1e-3
    ps, qs = (p + eps) / (1 + 3 * eps), (q + eps) / (1 + 3 * eps)
    expect = sum(a * math.log(a / b) for a, b in zip(ps[0].tolist(), qs[0].tolist()))
    assert policy_kl(p, q, smoothing=eps) == pytest.approx(expect)


def test_kl_is_zero_for_identical_policies_and_positive_otherwise():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(20, 295, generator=g, dtype=torch.float64).softmax(-1)
    assert policy_kl(p, p) == pytest.approx(0.0, abs=1e-12)
    assert marginal_kl(p, p) == pytest.approx(0.0, abs=1e-12)
    q = torch.rand(20, 295, generator=g, dtype=torch.float64).softmax(-1)
    assert policy_kl(p, q) > 0 and marginal_kl(p, q) >= 0
    assert marginal_kl(p, q, softmax=True) < marginal_kl(p, q)  # the legacy softmax flattens


def test_smoothing_keeps_rows_normalised_and_kl_finite():
    one_hot = torch.nn.functional.one_hot(torch.tensor([3, 7]), 295).double()
    s = smooth(one_hot)
    torch.testing.assert_close(s.sum(-1), torch.ones(2, dtype=torch.float64))
    assert math.isinf(kl(one_hot[:1], one_hot[1:]).item())
    assert math.isfinite(policy_kl(one_hot[:1], one_hot[1:]))


def test_counts_and_cell_mapping():
    cells = torch.tensor([[0, 0, 1, 2]])
    torch.testing.assert_close(counts_to_probs(cells, 4), torch.tensor([[0.5, 0.25, 0.25, 0.0]], dtype=torch.float64))
    centres = WORLD.centres[WORLD.free_ids]
    a, b = centres[10], centres[200]
    prey = torch.stack([a, a]).float()
    acts = torch.tensor([[[b[0], b[1], 0.0], [0.3, 0.3, 0.9]], [[a[0], a[1], 0.0], [b[0], b[1], 0.6]]])
    cells = actions_to_cells(acts, prey, WORLD, exact=True)
    assert cells.tolist() == [[200, 10], [10, 10]]  # a wait (> 0.5) is the current cell
    assert actions_to_cells(torch.tensor([[4, 5]]), prey[:1], WORLD).tolist() == [[4, 5]]
    obs11 = torch.arange(22.0).reshape(2, 11)
    assert to_layout(obs11, "paper10").shape == (2, 10) and not (to_layout(obs11, "paper10") == 7).any()


def test_cell_distribution_of_a_plain_module_policy():
    """Any TensorDict module writing ``action`` works: here one that always goes to free cell 42's centre."""
    target = WORLD.centres[WORLD.free_ids[42]].float()

    def policy(td):
        n = td.batch_size[0]
        return td.set("action", torch.cat([target, torch.zeros(1)]).expand(n, 3).clone())

    obs = torch.rand(5, 11)
    p = cell_distribution(policy, obs, "paper10", WORLD, samples=8)
    assert p.shape == (5, 295) and torch.all(p[:, 42] == 1.0)


def test_heldout_choice_matches_a_hand_computed_case():
    """F = 2, the agent always picks cell 0; mouse episode 0 plays [0, 0], episode 1 plays [0, 1]; grid {0.1, 0.5};
    leave-one-episode-out. π_w(0) = 1 − w/2, π_w(1) = w/2."""
    q = torch.tensor([1.0, 1.0, 1.0, 0.0], dtype=torch.float64)  # π(a_i|s_i) of the mouse's actions
    groups = torch.tensor([0, 0, 1, 1])
    grid = torch.tensor([0.1, 0.5], dtype=torch.float64)
    out = heldout_mixture(q, groups, 2, grid, folds=5)  # 5 folds requested, 2 episodes: 2 folds
    assert out["folds"] == 2
    # train on episode 1 ([0, 1]): ln .95 + ln .05 = −3.047 < ln .75 + ln .25 = −1.674 → w = 0.5 scores episode 0;
    # train on episode 0 ([0, 0]): ln .95 > ln .75 → w = 0.1 scores episode 1
    fold_of_ep0 = int(episode_folds(groups, 5)[0])
    assert out["fold_w"][fold_of_ep0] == 0.5 and out["fold_w"][1 - fold_of_ep0] == 0.1
    expect_cv = (2 * math.log(0.75) + math.log(0.95) + math.log(0.05)) / 4
    assert out["cv_loglik"] == pytest.approx(expect_cv)
    # all four: 3 ln .95 + ln .05 = −3.150 < 3 ln .75 + ln .25 = −2.249 → w* = 0.5, the grid's top
    assert out["w"] == 0.5 and out["w_at_upper_bound"]
    assert out["loglik"] == pytest.approx((3 * math.log(0.75) + math.log(0.25)) / 4)
    # the KL at w*: reference (0.8, 0.2) against (0.75, 0.25) in every state
    p_ref = torch.tensor([[0.8, 0.2]] * 4, dtype=torch.float64)
    p = torch.tensor([[1.0, 0.0]] * 4, dtype=torch.float64)
    res = heldout_kl(p_ref, p, torch.tensor([0, 0, 0, 1]), groups, grid)
    assert res["w"] == 0.5
    assert res["kl"] == pytest.approx(0.8 * math.log(0.8 / 0.75) + 0.2 * math.log(0.2 / 0.25))


def test_folds_are_whole_episodes_and_need_two():
    groups = torch.tensor([3, 3, 3, 7, 7, 9, 9, 9, 11, 12, 12])
    fold = episode_folds(groups, folds=3, seed=1)
    for g in groups.unique():
        assert fold[groups == g].unique().numel() == 1  # an episode is never split
    assert set(fold.tolist()) == {0, 1, 2}
    with pytest.raises(ValueError):
        episode_folds(torch.zeros(5, dtype=torch.long), folds=5)


def test_mixture_and_grid():
    g = mix_grid()
    assert g[0] == 0 and g[1] == pytest.approx(1e-6) and g[-1] == pytest.approx(1.0) and g.numel() == 32
    p = torch.nn.functional.one_hot(torch.tensor([2]), 4).double()
    torch.testing.assert_close(mix_uniform(p, 0.2), torch.tensor([[0.05, 0.05, 0.85, 0.05]], dtype=torch.float64))
    # additive smoothing is the same family: ε ↔ w = Fε / (1 + Fε)
    eps = 1e-3
    torch.testing.assert_close(smooth(p, eps), mix_uniform(p, 4 * eps / (1 + 4 * eps)))


def _mouse_like(n=60, episodes=4, f=295, seed=0):
    g = torch.Generator().manual_seed(seed)
    p_ref = (3 * torch.randn(n, f, generator=g, dtype=torch.float64)).softmax(-1)
    actions = torch.multinomial(p_ref, 1, generator=g).squeeze(1)  # the "mouse" follows the reference
    groups = torch.arange(n) % episodes
    return p_ref, actions, groups


def test_identical_policies_give_zero():
    p_ref, _, groups = _mouse_like()
    actions = p_ref.argmax(-1)  # the mouse's choices are the policy's most likely ones: no smoothing helps
    out = heldout_kl(p_ref, p_ref, actions, groups)
    assert out["w"] == 0.0 and out["kl"] == 0.0
    assert policy_kl(p_ref, p_ref, 1e-6) == pytest.approx(0.0, abs=1e-12)
    # whatever w* the data give, KL(π ‖ π_w) ≤ −log(1 − w)
    p_ref, actions, groups = _mouse_like(seed=1)
    out = heldout_kl(p_ref, p_ref, actions, groups)
    assert 0.0 <= out["kl"] <= -math.log(1 - out["w"]) + 1e-12


def test_always_disagreeing_greedy_agent_does_not_depend_on_eps():
    """A greedy agent that never picks the mouse's cell: the fixed-ε KL grows like −log ε (it measures the
    smoothing), the held-out KL is KL(π_ref ‖ U) with w* = 1 and log-likelihood −log F, and no ε enters it."""
    p_ref, actions, groups = _mouse_like()
    wrong = (actions + 1 + torch.arange(actions.numel()) % 7) % 295
    greedy = torch.nn.functional.one_hot(wrong, 295).double()
    fixed = [policy_kl(p_ref, greedy, e) for e in (1e-2, 1e-3, 1e-4, 1e-6)]
    assert all(a < b for a, b in zip(fixed, fixed[1:])) and fixed[-1] - fixed[1] > 5
    out = heldout_kl(p_ref, greedy, actions, groups)
    uniform = torch.full_like(p_ref, 1 / 295)
    assert out["w"] == 1.0 and out["kl"] == pytest.approx(float(kl(p_ref, uniform).mean()))
    assert out["cv_loglik"] == pytest.approx(-math.log(295))
    # the CLI rows: the held-out columns are the same for any fixed-ε grid
    from analysis.policy_kl import _row
    rows = [_row("greedy", "paper10", p_ref, greedy, actions, groups, eps, sens, mix_grid(), 5, 0, "heldout")
            for eps, sens in ((1e-3, (1e-2, 1e-3)), (1e-6, (1e-4, 1e-6, 1e-8)))]
    assert rows[0]["kl_fixed"] != rows[1]["kl_fixed"]
    for key in ("kl_nats", "kl_heldout", "w", "fold_w", "cv_loglik"):
        assert rows[0][key] == rows[1][key]


def test_heldout_kl_ranks_an_informative_agent_above_a_useless_one():
    p_ref, actions, groups = _mouse_like(n=120, episodes=6)
    g = torch.Generator().manual_seed(5)
    noisy = (p_ref.log() + torch.randn(p_ref.shape, generator=g, dtype=torch.float64)).softmax(-1)
    good, bad = heldout_kl(p_ref, noisy, actions, groups), heldout_kl(p_ref, torch.full_like(p_ref, 1 / 295),
                                                                      actions, groups)
    assert good["kl"] < bad["kl"] and good["cv_loglik"] > bad["cv_loglik"]


def test_cli_prints_the_table(tmp_path):
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    from hydra import compose, initialize_config_dir

    from training.train import run

    runs = {}
    for name in ("iql", "dqn"):   # trained in this process (the CLI under test is policy_kl's)
        runs[name] = tmp_path / name
        overrides = [f"agent={name}", "debug=tiny", "total_steps=60"]
        with initialize_config_dir(config_dir=str(root / "conf"), version_base="1.3"):
            run(compose(config_name="train", overrides=overrides), str(runs[name]), overrides)
    out = subprocess.run([sys.executable, "-m", "training.policy_kl", f"reference={runs['iql']}",
                          f"agents=[{runs['dqn']},{runs['iql']}]", f"hydra.run.dir={tmp_path / 'kl'}"],
                         cwd=root, check=True, capture_output=True, text=True).stdout
    assert "| agent |" in out and "dqn" in out and "Sensitivity" in out
    res = __import__("json").loads((tmp_path / "kl" / "kl.json").read_text())
    table, wrote = out.strip().rsplit("\n", 1)
    assert (tmp_path / "kl" / "kl.md").read_text().strip() == table.strip()
    assert wrote.startswith(f"wrote {tmp_path / 'kl'}: ") and "kl.json (" in wrote and "kl.md (" in wrote
    assert res["reference_categorical"] and res["definition"] == "heldout" and res["episodes"] == 2
    uniform, dqn, ref = res["rows"]
    assert uniform["run"] is None and uniform["cv_loglik"] == pytest.approx(-math.log(295))
    assert set(dqn["kl_fixed_sensitivity"]) == {"0.01", "0.001", "0.0001", "1e-06"}
    assert dqn["kl_nats"] == dqn["kl_heldout"] and 0 <= dqn["w"] <= 1 and len(dqn["fold_w"]) == 2
    assert dqn["kl_nats"] > 0 and math.isfinite(dqn["cv_loglik"])
    # the reference against itself: 0 at fixed ε, at most −log(1 − w*) held out
    assert ref["in_sample"] and ref["kl_fixed"] == pytest.approx(0.0, abs=1e-9)
    assert ref["kl_heldout"] >= 0
    if ref["w"] < 1:
        assert ref["kl_heldout"] <= -math.log(1 - ref["w"]) + 1e-9
    # the old definition as the primary one
    subprocess.run([sys.executable, "-m", "training.policy_kl", f"reference={runs['iql']}", f"agents=[{runs['dqn']}]",
                    "definition=fixed", "smoothing=1e-4", "sensitivity=[1e-4]", f"hydra.run.dir={tmp_path / 'kl2'}"],
                   cwd=root, check=True, capture_output=True)
    fixed = __import__("json").loads((tmp_path / "kl2" / "kl.json").read_text())["rows"][1]
    assert fixed["kl_nats"] == fixed["kl_fixed"] == pytest.approx(fixed["kl_fixed_sensitivity"]["0.0001"])
    assert fixed["kl_heldout"] == pytest.approx(dqn["kl_heldout"])  # ε never enters the held-out KL
