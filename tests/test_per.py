"""PER: new rows at max priority, sampling frequencies follow p^α after update_priority (transitions and
windows), the IS-weight formula, β annealing (per sample and explicit), flat-index updates."""
import pytest
import torch
from tensordict import TensorDict

from buffers import per_buffer
from replay import PrioritizedWindowSampler


def episode(eid: int, length: int) -> TensorDict:
    t = torch.arange(length, dtype=torch.float32)[:, None]
    last = torch.zeros(length, 1, dtype=torch.bool)
    last[-1] = True
    return TensorDict({"observation": t, "action": torch.zeros(length, 1),
                       "episode": torch.full((length,), eid, dtype=torch.int64),
                       "next": {"observation": t + 1, "reward": torch.zeros(length, 1), "terminated": last,
                                "truncated": torch.zeros_like(last), "done": last}}, batch_size=[length])


def test_new_rows_get_max_priority():
    rb = per_buffer(100, 4, slice_len=1, seed=0)
    rb.extend(episode(0, 10))
    assert torch.equal(rb.sampler.priorities[:10], torch.ones(10, dtype=torch.float64))
    rb.update_priority(torch.tensor([2, 3]), torch.tensor([5.0, -7.0]))     # |δ| taken
    assert rb.sampler.priorities[3].item() == pytest.approx(7 + 1e-6)
    rb.extend(episode(1, 5))
    assert torch.allclose(rb.sampler.priorities[10:15], torch.full((5,), 7 + 1e-6, dtype=torch.float64))


def test_transition_frequencies_follow_priorities():
    n, draws = 8, 40_000
    rb = per_buffer(100, draws, slice_len=1, seed=1, alpha=0.6)
    rb.extend(episode(0, n))
    pr = torch.tensor([0.1, 1.0, 2.0, 4.0, 0.5, 3.0, 8.0, 0.0])
    rb.update_priority(torch.arange(n), pr)
    s = rb.sample()
    freq = torch.bincount(s["index"], minlength=n).double() / draws
    p = (pr.double().abs() + 1e-6) ** 0.6
    expect = p / p.sum()
    assert (freq - expect).abs().max() < 0.01
    _, probs = rb.sampler.probabilities(rb.storage)
    assert torch.allclose(probs, expect)


def test_window_mode_draws_only_valid_starts_with_priority_frequencies():
    H, Bw = 3, 20_000
    rb = per_buffer(100, Bw, slice_len=H, seed=2)
    rb.extend(episode(0, 5))      # starts 0, 1, 2
    rb.extend(episode(1, 2))      # too short
    rb.extend(episode(2, 4))      # starts 7, 8
    starts = torch.tensor([0, 1, 2, 7, 8])
    pr = torch.tensor([1.0, 0.2, 3.0, 6.0, 0.7])
    rb.update_priority(starts, pr)
    s = rb.sample().reshape(Bw, H)
    got = s["index"][:, 0]
    assert set(got.tolist()) <= set(starts.tolist())
    assert (s["episode"] == s["episode"][:, :1]).all()
    freq = torch.stack([(got == k).double().mean() for k in starts])
    p = (pr.double() + 1e-6) ** 0.6
    assert (freq - p / p.sum()).abs().max() < 0.015
    # IS weight constant within a window
    assert (s["priority_weight"] == s["priority_weight"][:, :1]).all()


def test_importance_weights_formula_and_flat_index_update():
    H, Bw = 2, 64
    rb = per_buffer(100, Bw, slice_len=H, seed=3, alpha=0.7, beta=0.5, beta_steps=1000)
    rb.extend(episode(0, 12))
    s = rb.sample()
    rb.update_priority(s["index"], torch.rand(Bw, generator=torch.Generator().manual_seed(0)) * 3)  # flat [B·H]
    sampler = rb.sampler
    beta = sampler.beta
    s = rb.sample().reshape(Bw, H)
    starts, P = sampler.probabilities(rb.storage)
    N = starts.numel()
    w_all = (N * P) ** -beta
    lookup = dict(zip(starts.tolist(), (w_all / w_all.max()).tolist()))
    expect = torch.tensor([lookup[i] for i in s["index"][:, 0].tolist()], dtype=torch.float32)
    assert torch.allclose(s["priority_weight"][:, 0], expect, rtol=1e-5)
    assert s["priority_weight"].max() <= 1.0
    with pytest.raises(ValueError, match="indices for"):
        rb.update_priority(torch.arange(5), torch.ones(3))


def test_beta_annealing_per_sample_and_explicit():
    rb = per_buffer(100, 4, slice_len=1, seed=4, beta=0.4, beta_steps=10)
    rb.extend(episode(0, 10))
    assert rb.sampler.beta == pytest.approx(0.4)
    for _ in range(5):
        rb.sample()
    assert rb.sampler.beta == pytest.approx(0.4 + 0.6 * 5 / 10)
    for _ in range(20):
        rb.sample()
    assert rb.sampler.beta == pytest.approx(1.0)
    s = PrioritizedWindowSampler(1, beta_steps=4, anneal_on_sample=False)
    s.step(2)
    assert s.beta == pytest.approx(0.7)
    rb2 = per_buffer(100, 4, slice_len=1, seed=4, anneal_on_sample=False)
    rb2.extend(episode(0, 10))
    rb2.sample()
    assert rb2.sampler.beta == pytest.approx(0.4)


def test_priorities_survive_wrap_and_state_dict():
    rb = per_buffer(20, 4, slice_len=1, seed=5)
    rb.extend(episode(0, 15))
    rb.update_priority(torch.arange(15), torch.linspace(0, 9, 15))
    rb.extend(episode(1, 10))               # overwrites rows 15..19, 0..4 with the max priority
    pr = rb.sampler.priorities
    assert torch.allclose(pr[:5], torch.full((5,), 9 + 1e-6, dtype=torch.float64))
    sd = rb.sampler.state_dict()
    fresh = PrioritizedWindowSampler(1)
    fresh.load_state_dict(sd)
    assert torch.equal(fresh.priorities, pr) and fresh.beta == rb.sampler.beta


def test_bad_options():
    with pytest.raises(ValueError, match="alpha"):
        PrioritizedWindowSampler(1, alpha=-1)
    with pytest.raises(ValueError, match="beta"):
        PrioritizedWindowSampler(1, beta=1.5)
    with pytest.raises(ValueError, match="eps"):
        PrioritizedWindowSampler(1, eps=0)
