"""The chunked, head-by-head VP grid evaluation (``QEnsemble.forward_grid``) equals the plain formula: the Q
ensemble's own ``forward`` over concat(z, a) for every (state, action) pair, decoded, then ``variance_over``.

Tolerance (fp32): the two differ only in summation order (split first layer, 2-D vs batched matmuls, chunking), so
values agree to rtol 1e-5 / atol 1e-6 and penalties to rtol 1e-4 / atol 1e-7.
"""
import pytest
import torch

from losses import VariancePenalizedTarget, variance_over
from losses.value_estimators import VARIANCE_MODES
from modules import ModelConfig, WorldModel
from modules.ensemble import QEnsemble

TINY = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_q=3, num_bins=21, dropout=0.0)
SMALL = dict(latent_dim=128, enc_dim=256, mlp_dim=256, num_q=5, num_bins=101, dropout=0.0, activation="silu")
VALUE_TOL = dict(rtol=1e-5, atol=1e-6)
PENALTY_TOL = dict(rtol=1e-4, atol=1e-7)


def _model(cfg, scale=0.3, seed=0):
    wm = WorldModel(ModelConfig(**cfg))
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # non-zero output layers and LayerNorm affines, so values differ between heads/actions
        for p in wm.q_ensemble.parameters():
            p.add_(torch.randn(p.shape, generator=g) * scale)
    return wm


def _pairs(z, actions):
    """concat(z_b, a_g) for all pairs → [B, G, Z + A]."""
    b, g = z.shape[0], actions.shape[0]
    return torch.cat([z[:, None].expand(b, g, -1), actions[None].expand(b, g, -1)], -1)


def _plain_penalty(est, z, actions):
    """The formula, written directly: forward over all pairs, decode, variance, clamp, α."""
    wm = est.world_model
    with torch.no_grad():
        values = wm.twohot.decode(wm.q_ensemble.eval()(_pairs(z, actions)))       # [K, B, G, 1]
    return est.alpha * variance_over(values, est.variance).clamp(0.0, est.max_variance)


@pytest.mark.parametrize("variance", VARIANCE_MODES)
@pytest.mark.parametrize("actions", ["grid", "sample"])
@pytest.mark.parametrize("chunk_rows", [None, 1, 37])  # default; one state per chunk; a ragged last chunk
def test_penalty_equals_the_plain_formula(variance, actions, chunk_rows):
    wm = _model(TINY)
    z = wm.encode(torch.randn(7, 10, generator=torch.Generator().manual_seed(1))).detach()
    gen = torch.Generator().manual_seed(3)
    est = VariancePenalizedTarget(wm, generator=gen, grid_size=4, actions=actions, variance=variance,
                                  chunk_rows=chunk_rows)
    acts = est.action_set()
    gen.manual_seed(3)  # the penalty draws the same sampled actions again
    penalty = est.penalty(z)
    expected = _plain_penalty(est, z, acts)
    assert penalty.shape == (7, 1) and (expected > 0).all()
    torch.testing.assert_close(penalty, expected, **PENALTY_TOL)


def test_penalty_equals_the_plain_formula_at_the_small_preset_widths():
    """The paper's 20 × 20 grid at the small preset's widths (128 / 256 / 5 heads / 101 bins), a few states."""
    wm = _model(SMALL, scale=0.03)
    z = wm.encode(torch.randn(2, 3, 10, generator=torch.Generator().manual_seed(2))).detach()   # [B, H, Z]
    est = VariancePenalizedTarget(wm)
    penalty = est.penalty(z)
    expected = _plain_penalty(est, z.reshape(6, -1), est.action_set()).reshape(2, 3, 1)
    assert penalty.shape == (2, 3, 1) and (penalty > 1e-3).all() and (penalty < 0.2 * 1000).all()  # not clamped
    torch.testing.assert_close(penalty, expected, **PENALTY_TOL)
    torch.testing.assert_close(VariancePenalizedTarget(wm, chunk_rows=400).penalty(z), penalty, **PENALTY_TOL)


@pytest.mark.parametrize("chunk_rows", [None, 1, 10])
def test_forward_grid_equals_forward_over_all_pairs(chunk_rows):
    q = QEnsemble(7, [16, 12], 5, num_heads=3)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in q.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)
    z, a = torch.randn(6, 4, generator=g), torch.randn(9, 3, generator=g)
    brute = q(_pairs(z, a))                                                          # [K, B, G, out]
    torch.testing.assert_close(q.forward_grid(z, a, chunk_rows=chunk_rows), brute, **VALUE_TOL)
    decoded = q.forward_grid(z, a, decode=lambda x: x.sum(-1, keepdim=True), chunk_rows=chunk_rows)
    # a sum of `out` values, each within atol: up to out * atol apart (seen: 1.3e-6 under pytest-xdist)
    torch.testing.assert_close(decoded, brute.sum(-1, keepdim=True), rtol=VALUE_TOL["rtol"],
                               atol=VALUE_TOL["atol"] * brute.shape[-1])


def test_forward_grid_needs_no_graph_and_rejects_bad_shapes():
    q = QEnsemble(7, [16], 5, num_heads=2)
    z, a = torch.randn(3, 4, requires_grad=True), torch.randn(2, 3)
    assert not q.forward_grid(z, a).requires_grad
    with pytest.raises(ValueError, match="forward_grid takes"):
        q.forward_grid(z[None], a)
    with pytest.raises(ValueError, match="at least one"):
        q.forward_grid(z[:0], a)


def test_penalty_runs_without_dropout_and_restores_the_mode():
    wm = _model({**TINY, "dropout": 0.5})
    wm.train()
    z = wm.encode(torch.randn(4, 10)).detach()
    est = VariancePenalizedTarget(wm, grid_size=3)
    penalty = est.penalty(z)
    assert wm.q_ensemble.training
    torch.testing.assert_close(penalty, _plain_penalty(est, z, est.action_set()), **PENALTY_TOL)
    torch.testing.assert_close(est.penalty(z), penalty)  # deterministic: no dropout in the target


def test_chunk_rows_must_be_positive():
    with pytest.raises(ValueError, match="chunk_rows"):
        VariancePenalizedTarget(_model(TINY), chunk_rows=0)


CPU = dict(latent_dim=64, enc_dim=128, mlp_dim=128, num_q=5, num_bins=101, dropout=0.0, activation="silu")


def _frozen_rows(wm, n_distinct=5, copies=(1, 40, 3, 200, 8), seed=2):
    """Latents of a late-training batch: a few distinct states, most rows copies of one (a frozen goal state)."""
    z = wm.encode(torch.randn(n_distinct, 10, generator=torch.Generator().manual_seed(seed))).detach()
    rows = torch.cat([z[i:i + 1].expand(c, -1) for i, c in enumerate(copies)])
    return rows[torch.randperm(rows.shape[0], generator=torch.Generator().manual_seed(seed))]


@pytest.mark.parametrize("cfg", [TINY, CPU])
@pytest.mark.parametrize("actions,variance", [("grid", "joint"), ("sample", "ensemble"), ("grid", "actions")])
def test_dedup_penalty_is_bit_identical(cfg, actions, variance):
    """Once per distinct latent, gathered back: exactly (bit for bit) the penalty of every row, any batch shape."""
    wm = _model(cfg)
    z = _frozen_rows(wm).reshape(3, -1, cfg["latent_dim"])                  # [3, 84, Z]: a [B, H] batch
    out = {}
    for dedup in (True, False):
        est = VariancePenalizedTarget(wm, generator=torch.Generator().manual_seed(3), grid_size=4,
                                      actions=actions, variance=variance, dedup=dedup)
        out[dedup] = est.penalty(z)
    assert out[True].shape == (3, 84, 1) and (out[False] > 0).all()
    assert torch.equal(out[True], out[False])


def test_dedup_leaves_the_whole_loss_bit_identical():
    """A TD-MPC2 update's losses with VP on a batch whose next observations repeat: the same bits either way."""
    from tensordict import TensorDict

    from losses import TDMPC2Loss

    g = torch.Generator().manual_seed(1)
    frozen = torch.randn(1, 10, generator=g)
    nxt = torch.randn(16, 3, 10, generator=g)
    nxt[4:] = frozen                                                        # 36 of 48 rows at one frozen state
    batch = TensorDict({"observation": torch.randn(16, 3, 10, generator=g), "action": torch.rand(16, 3, 3, generator=g),
                        ("next", "observation"): nxt,
                        ("next", "reward"): -(torch.rand(16, 3, 1, generator=g) < 0.3).float(),
                        ("next", "terminated"): torch.zeros(16, 3, 1, dtype=torch.bool)}, [16, 3])
    out = {}
    for dedup in (True, False):
        torch.manual_seed(0)                                                # the model's initial weights
        wm = _model(CPU)
        loss = TDMPC2Loss(wm, discount=0.995, seed=0)
        loss.make_value_estimator(VariancePenalizedTarget, grid_size=4, dedup=dedup)
        res = loss(batch.clone())
        sum(v for k, v in res.items() if k.startswith("loss_")).backward()
        out[dedup] = (res, [p.grad.clone() for p in wm.parameters() if p.grad is not None])
    for key in out[True][0].keys():
        assert torch.equal(out[True][0][key], out[False][0][key]), key
    assert all(torch.equal(a, b) for a, b in zip(out[True][1], out[False][1]))
