"""TISB: the batch negative fraction in pool and anchored modes (and the cap when negatives are scarce), the
fraction validation, and the amplifier acting on sampled copies only."""
import pytest
import torch
from tensordict import TensorDict

from buffers import tisb_buffer
from replay import NegativeRewardAmplifier, TISBSampler

B, H = 256, 3


def episode(eid: int, length: int, neg_at=()) -> TensorDict:
    t = torch.arange(length, dtype=torch.float32)[:, None]
    reward = torch.zeros(length, 1)
    reward[-1] = 1.0                                  # goal reward at the end
    for j in neg_at:
        reward[j] = -1.0
    last = torch.zeros(length, 1, dtype=torch.bool)
    last[-1] = True
    return TensorDict({"observation": t, "action": torch.zeros(length, 1),
                       "episode": torch.full((length,), eid, dtype=torch.int64),
                       "next": {"observation": t + 1, "reward": reward, "terminated": last,
                                "truncated": torch.zeros_like(last), "done": last}}, batch_size=[length])


def fill(rb, n_eps=60, length=30, neg_every=1, neg_pos=(10,)):
    for e in range(n_eps):
        rb.extend(episode(e, length, neg_at=neg_pos if e % neg_every == 0 else ()))


def neg_share(sample):
    s = sample.reshape(B, H)
    assert (s["episode"] == s["episode"][:, :1]).all()
    assert (s["index"][:, 1:] - s["index"][:, :-1] == 1).all()
    return (s["next", "reward"] < 0).any(1).float().mean().item()


def storage_window_share(rb):
    idx = rb.sampler._index(rb.storage)
    _, neg_win = rb.sampler._negatives(rb.storage, idx)
    return neg_win[idx.starts].float().mean().item()


@pytest.mark.parametrize("f", [0.0, 0.35, 0.5, 1.0])
def test_pool_mode_hits_fraction_when_negatives_are_plentiful(f):
    rb = tisb_buffer(10_000, B, H, seed=0, fraction=f, mode="pool")
    fill(rb, neg_pos=(5, 15, 25))                     # 9 of 28 windows per episode are negative: p ≈ 0.32
    p = storage_window_share(rb)
    assert 0.3 < p < 0.34 and 5 * p > 1.2            # the pool of 5B windows holds ≈ 1.6B negatives ≥ f·B
    for _ in range(5):
        s = rb.sample()
        share = neg_share(s)
        assert share == int(B * f) / B               # every f, the paper's 0.5 included
        assert torch.allclose(s["negative_share"], torch.tensor(share))
    assert rb.sampler.last_negative_share == share


def test_pool_mode_caps_when_negatives_are_scarce():
    rb = tisb_buffer(10_000, B, H, seed=1, fraction=0.5, mode="pool")
    fill(rb, n_eps=100, neg_every=10)                 # p ≈ 0.0107 → cap ≈ min(0.5, 5p) ≈ 0.054
    p = storage_window_share(rb)
    shares = torch.tensor([neg_share(rb.sample()) for _ in range(20)])
    assert abs(shares.mean().item() - 5 * p) < 0.02
    assert (shares < 0.5).all()


def test_anchored_mode_uniform_fill():
    f = 0.5
    rb = tisb_buffer(10_000, B, H, seed=2, fraction=f, mode="anchored")
    fill(rb, neg_every=2)
    p = storage_window_share(rb)
    shares = torch.tensor([neg_share(rb.sample()) for _ in range(20)])
    assert (shares >= int(B * f) / B).all()           # at least the anchored windows
    assert abs(shares.mean().item() - (f + (1 - f) * p)) < 0.02


@pytest.mark.parametrize("f", [0.25, 0.5, 0.75])
def test_anchored_mode_exact_with_non_negative_fill(f):
    rb = tisb_buffer(10_000, B, H, seed=3, fraction=f, mode="anchored", fill="non_negative")
    fill(rb, neg_every=4)
    for _ in range(3):
        assert neg_share(rb.sample()) == int(B * f) / B


def test_anchored_position_uniform_and_clipped():
    """A lone negative at the first row of its episode: the clipped window always starts there."""
    rb = tisb_buffer(1000, B, H, seed=4, fraction=1.0, mode="anchored")
    rb.extend(episode(0, 10, neg_at=(0,)))
    rb.extend(episode(1, 10, neg_at=(5,)))
    s = rb.sample().reshape(B, H)
    starts = s["index"][:, 0]
    assert set(starts[s["episode"][:, 0] == 0].tolist()) == {0}
    ep1 = starts[s["episode"][:, 0] == 1]
    assert set(ep1.tolist()) == {13, 14, 15}          # negative at row 15: positions 0, 1, 2 in the window
    counts = torch.bincount(ep1 - 13, minlength=3).float()
    assert (counts / counts.sum() - 1 / 3).abs().max() < 0.12


def test_anchored_without_negatives_falls_back_to_uniform():
    rb = tisb_buffer(1000, B, H, seed=5, fraction=0.5, mode="anchored")
    fill(rb, n_eps=5, neg_pos=())
    s = rb.sample()
    assert neg_share(s) == 0.0 and s["negative_share"].max() == 0


def test_fraction_validation():
    for bad in (-0.1, 1.01, float("nan")):
        with pytest.raises(ValueError, match=r"fraction must be within \[0, 1\]"):
            TISBSampler(bad)
    with pytest.raises(ValueError, match="mode"):
        TISBSampler(0.5, mode="exact")
    with pytest.raises(ValueError, match="pool_factor"):
        TISBSampler(0.5, pool_factor=0)


def test_amplification_only_at_sampling():
    rb = tisb_buffer(1000, B, H, seed=6, fraction=0.5, amplification=200.0)
    fill(rb, n_eps=10)
    stored = rb.storage._storage.get(("next", "reward"))[: len(rb)].clone()
    s = rb.sample()
    raw = stored[s["index"]]
    expect = torch.where(raw < 0, raw * 200, raw)
    assert torch.equal(s["next", "reward"], expect)
    assert (s["next", "reward"] == -200).any() and (s["next", "reward"] == 1).any()
    assert torch.equal(rb.storage._storage.get(("next", "reward"))[: len(rb)], stored)   # storage unchanged


def test_amplifier_separate_key_and_factor():
    rb = tisb_buffer(1000, B, H, seed=7, amplification=50.0, amplified_key=("next", "reward_amplified"))
    fill(rb, n_eps=10)
    s = rb.sample()
    r, ra = s["next", "reward"], s["next", "reward_amplified"]
    assert (r >= -1).all() and torch.equal(ra, torch.where(r < 0, r * 50, r))
    amp = NegativeRewardAmplifier()
    td = TensorDict({"next": {"reward": torch.tensor([[-1.0], [0.0], [2.0], [-0.5]])}}, [4])
    assert amp(td)["next", "reward"].flatten().tolist() == [-200.0, 0.0, 2.0, -100.0]
    with pytest.raises(ValueError):
        NegativeRewardAmplifier(factor=-2)
