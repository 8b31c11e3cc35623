"""World-model components: shapes and keys, SimNorm, two-hot, ensemble equivalences, init."""
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from modules import ModelConfig, QEnsemble, SimNorm, TwoHot, WorldModel, symexp, symlog
from modules.layers import MishComposed

TINY = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_q=3, num_bins=21)


def test_simnorm_groups_sum_to_one():
    x = torch.randn(4, 5, 32)
    y = SimNorm(8)(x)
    assert y.shape == x.shape
    torch.testing.assert_close(y.view(4, 5, 4, 8).sum(-1), torch.ones(4, 5, 4))
    assert (y >= 0).all()


@settings(max_examples=50, deadline=None)
@given(st.floats(-2000, 2000))
def test_twohot_round_trip(x):
    th = TwoHot(101, -10, 10)
    t = torch.tensor([[x]])
    probs = th.encode(t)
    assert probs.shape == (1, 101)
    torch.testing.assert_close(probs.sum(-1), torch.ones(1))
    assert (probs > 0).sum() <= 2
    # decoding the exact two-hot distribution (as logits = log probs) returns x
    dec = th.decode(torch.log(probs.clamp_min(1e-30)))
    torch.testing.assert_close(dec, t, rtol=1e-4, atol=1e-3)


def test_twohot_regression_modes():
    x = torch.randn(6, 1) * 5
    assert torch.allclose(TwoHot(1).decode(symlog(x)), x, atol=1e-5)
    assert torch.allclose(symexp(symlog(x)), x, atol=1e-5)
    assert TwoHot(0).loss(x, x).abs().max() == 0
    with pytest.raises(ValueError):
        TwoHot(2)


def test_mish_composed_matches_mish():
    x = torch.randn(1000) * 4
    torch.testing.assert_close(MishComposed()(x), torch.nn.Mish()(x), atol=1e-6, rtol=1e-5)


def test_ensemble_equals_separate_heads_and_grid():
    torch.manual_seed(0)
    q = QEnsemble(7, [16, 16], 5, num_heads=3, act="silu", dropout=0.0)
    for w in q.weights:
        torch.nn.init.normal_(w)  # non-zero last layer for a meaningful comparison
    x = torch.randn(4, 7)
    out = q(x)
    assert out.shape == (3, 4, 5)
    for k in range(3):  # head k by hand
        h = x
        for i in range(3):
            h = h @ q.weights[i][k] + q.biases[i][k]
            if i < 2:
                h = torch.nn.functional.layer_norm(h, (16,)) * q.ln_weights[i][k] + q.ln_biases[i][k]
                h = torch.nn.functional.silu(h)
        torch.testing.assert_close(out[k], h, atol=1e-5, rtol=1e-5)
    heads = torch.tensor([2, 0])
    torch.testing.assert_close(q(x, heads=heads), out[heads])  # evaluating only some heads: the same values
    z, a = torch.randn(6, 4), torch.randn(9, 3)
    grid = q.forward_grid(z, a)
    brute = q(torch.cat([z[:, None].expand(6, 9, 4), a[None].expand(6, 9, 3)], -1))
    torch.testing.assert_close(grid, brute, atol=1e-5, rtol=1e-5)


def test_ensemble_target_never_drops_out():
    q = QEnsemble(4, [64], 3, num_heads=2, dropout=0.5)
    tgt = q.make_target()
    tgt.train()
    x = torch.randn(32, 4)
    torch.testing.assert_close(tgt(x), tgt(x))
    assert not any(p.requires_grad for p in tgt.parameters())
    for p in q.parameters():
        p.data.add_(1.0)
    tgt.soft_update_(q, 1.0)
    for p, s in zip(tgt.parameters(), q.parameters()):
        torch.testing.assert_close(p, s)


def test_world_model_keys_shapes_and_zero_init():
    wm = WorldModel(ModelConfig(**TINY))
    td = TensorDict(observation=torch.randn(5, 10), batch_size=[5])
    wm.encoder(td)
    td["tdmpc2", "action"] = torch.rand(5, 3) * 2 - 1
    wm.dynamics(td)
    wm.reward(td)
    wm.qs(td)
    z, a = td["tdmpc2", "latent"], td["tdmpc2", "action"]
    assert z.shape == (5, 16) and td["tdmpc2", "next_latent"].shape == (5, 16)
    assert td["tdmpc2", "reward_logits"].shape == (5, 21) and td["tdmpc2", "q_logits"].shape == (5, 3, 21)
    assert torch.allclose(wm.twohot.decode(td["tdmpc2", "reward_logits"]), torch.zeros(5, 1), atol=1e-6)
    assert torch.allclose(wm.q(z, a, reduce="all"), torch.zeros(3, 5, 1), atol=1e-6)
    # the modules compute what the tensor methods do
    torch.testing.assert_close(td["tdmpc2", "next_latent"], wm.next(z, a))
    torch.testing.assert_close(td["tdmpc2", "q_logits"], wm.q_logits(z, a).movedim(0, -2))
    pi, info = wm.pi(z)
    assert pi.shape == (5, 3) and (pi.abs() <= 1).all() and info["log_prob"].shape == (5, 1)
    a_det, _ = wm.pi(z, deterministic=True)
    torch.testing.assert_close(a_det, info["mean"])
    wm.policy(td, deterministic=True)
    torch.testing.assert_close(td["tdmpc2", "action"], a_det)
    torch.testing.assert_close(td["tdmpc2", "action_mean"], a_det)
    g1, g2 = torch.Generator().manual_seed(4), torch.Generator().manual_seed(4)
    wm.q_value(td, reduce="min", target=True, generator=g1)
    torch.testing.assert_close(td["tdmpc2", "q_value"], wm.q(z, a_det, reduce="min", target=True, generator=g2))


def test_action_maps_round_trip():
    wm = WorldModel(ModelConfig(**TINY))
    a = torch.rand(8, 3)
    torch.testing.assert_close(wm.to_env(wm.to_agent(a)), a)
    assert torch.allclose(wm.to_agent(torch.tensor([[0.5, 0.5, 0.5]])), torch.zeros(1, 3))
    unit = WorldModel(ModelConfig(**TINY, action_space="unit"))
    torch.testing.assert_close(unit.to_agent(a), a)


def test_presets_have_the_documented_sizes():
    assert WorldModel(ModelConfig(latent_dim=128, mlp_dim=256)).num_parameters() == pytest.approx(1.03e6, rel=0.01)
    assert WorldModel(ModelConfig()).num_parameters() == pytest.approx(4.94e6, rel=0.01)


def test_bad_configs_fail_clearly():
    with pytest.raises(ValueError, match="divisible"):
        ModelConfig(latent_dim=30)
    with pytest.raises(TypeError, match="unknown model option"):
        ModelConfig.from_kwargs(latnt_dim=32)
    with pytest.raises(ValueError, match="activation"):
        WorldModel(ModelConfig(**TINY, activation="tanhh"))
    with pytest.raises(ValueError, match="at least 2"):
        QEnsemble(4, [8], 3, num_heads=1)
