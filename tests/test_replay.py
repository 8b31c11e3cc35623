"""Window sampler and replay factory: windows never cross episodes or the wrap point, short episodes skipped,
episode weighting, reproducibility, state round trip for every buffer kind, clear errors."""
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

import replay
from buffers import per_buffer, tisb_buffer, uniform_buffer
from replay import PrioritizedWindowSampler, TISBSampler, WindowSampler

D, A = 3, 2
BUILDERS = {"uniform": uniform_buffer, "per": per_buffer, "tisb": tisb_buffer}


def episode(eid: int, length: int, terminated: bool = True, neg_at=()) -> TensorDict:
    """One episode of ``length`` rows; observation[0] = step t, [1] = episode id; next obs = t+1."""
    t = torch.arange(length, dtype=torch.float32)
    obs = torch.stack([t, torch.full_like(t, eid), torch.zeros_like(t)], -1)
    nxt = obs.clone()
    nxt[:, 0] += 1
    reward = torch.zeros(length, 1)
    for j in neg_at:
        reward[j] = -1.0
    last = torch.zeros(length, 1, dtype=torch.bool)
    last[-1] = True
    term, trunc = (last, torch.zeros_like(last)) if terminated else (torch.zeros_like(last), last)
    return TensorDict({"observation": obs, "action": torch.zeros(length, A),
                       "episode": torch.full((length,), eid, dtype=torch.int64),
                       "next": {"observation": nxt, "reward": reward, "terminated": term, "truncated": trunc,
                                "done": last}}, batch_size=[length])


def valid_starts_brute(rb, H):
    """Valid window starts by a plain loop over the filled storage."""
    n = len(rb)
    ep = rb.storage._storage.get("episode")[:n]
    done = rb.storage._storage.get(("next", "done"))[:n, 0]
    out = []
    for s in range(n - H + 1):
        if all(ep[s + k] == ep[s] for k in range(H)) and not any(done[s + k] for k in range(H - 1)):
            out.append(s)
    return out


def check_windows(sample, B, H):
    s = sample.reshape(B, H)
    idx = s["index"]
    assert (idx[:, 1:] - idx[:, :-1] == 1).all(), "window crosses the storage wrap point"
    assert (s["episode"] == s["episode"][:, :1]).all(), "window crosses an episode"
    # consecutive transitions: o_{t+1} of row k is o_t of row k+1
    assert torch.equal(s["next", "observation"][:, :-1], s["observation"][:, 1:])
    assert not s["next", "done"][:, :-1].any()


@settings(max_examples=40, deadline=None)
@given(lengths=st.lists(st.integers(1, 12), min_size=1, max_size=12), capacity=st.integers(8, 50),
       H=st.integers(1, 4), weighting=st.sampled_from(["episode", "window"]), seed=st.integers(0, 10_000))
def test_windows_never_cross_episodes_or_wrap(lengths, capacity, H, weighting, seed):
    rb = uniform_buffer(capacity, batch_size=16, slice_len=H, seed=seed, weighting=weighting)
    for eid, L in enumerate(lengths):
        rb.extend(episode(eid, min(L, capacity), terminated=bool(eid % 2)))
        brute = valid_starts_brute(rb, H)
        assert rb.sampler._index(rb.storage).starts.tolist() == brute
        if not brute:
            assert not rb.can_sample()
            continue
        s = rb.sample()
        assert s.shape == (16 * H,)
        check_windows(s, 16, H)
        assert set(s.reshape(16, H)["index"][:, 0].tolist()) <= set(brute)


def test_short_terminated_episodes_are_skipped():
    rb = uniform_buffer(100, batch_size=256, slice_len=3, seed=0)
    for eid, L in enumerate([2, 5, 1, 4, 3]):
        rb.extend(episode(eid, L))
    s = rb.sample().reshape(256, 3)
    assert set(s["episode"][:, 0].tolist()) == {1, 3, 4}
    starts = set(s["index"][:, 0].tolist())
    assert starts == {2, 3, 4, 8, 9, 12}           # ep1 rows 2..6, ep3 rows 8..11, ep4 rows 12..14


def test_sampling_while_filling_and_empty_error():
    rb = uniform_buffer(100, batch_size=4, slice_len=3, seed=0)
    assert not rb.can_sample()
    rb.extend(episode(0, 2))
    assert not rb.can_sample()
    with pytest.raises(RuntimeError, match="no valid window"):
        rb.sample()
    rb.extend(episode(1, 3))
    assert rb.can_sample()
    assert (rb.sample()["episode"] == 1).all()


def test_wrapped_episode_and_cursor():
    """Capacity 10: episode 2 wraps around; windows stay linear and never straddle the write cursor."""
    rb = uniform_buffer(10, batch_size=512, slice_len=3, seed=1, weighting="window")
    rb.extend(episode(0, 3))      # rows 0..2
    rb.extend(episode(1, 3))      # rows 3..5
    rb.extend(episode(2, 8))      # rows 6..9 then 0..3 (wraps; ep1 keeps rows 4, 5 only)
    s = rb.sample()
    check_windows(s, 512, 3)
    assert set(s.reshape(512, 3)["index"][:, 0].tolist()) == {0, 1, 6, 7}
    # the "episode" weighting merges the two pieces of the wrapped episode into one group of 4 starts
    idx = rb.sampler._index(rb.storage)
    assert idx.group_count.tolist() == [4]
    assert sorted(idx.group_starts.tolist()) == [0, 1, 6, 7]


def test_episode_weighting_vs_window_weighting():
    for weighting, expect in [("episode", 0.5), ("window", 2 / 40)]:
        rb = uniform_buffer(1000, batch_size=4000, slice_len=3, seed=0, weighting=weighting)
        rb.extend(episode(0, 4))
        rb.extend(episode(1, 40))
        share0 = (rb.sample().reshape(4000, 3)["episode"][:, 0] == 0).float().mean().item()
        assert abs(share0 - expect) < 0.03, (weighting, share0)


def test_reproducible_given_seed_and_standalone_sampler_seed():
    def draw(seed):
        rb = uniform_buffer(200, batch_size=8, slice_len=3, seed=seed)
        for e in range(10):
            rb.extend(episode(e, 7))
        return torch.cat([rb.sample()["index"] for _ in range(3)])

    assert torch.equal(draw(3), draw(3))
    assert not torch.equal(draw(3), draw(4))
    a, b = WindowSampler(3, seed=5), WindowSampler(3, seed=5)
    rb_a = uniform_buffer(50, 4, 3)
    rb_a.extend(episode(0, 20))
    assert torch.equal(a.sample(rb_a.storage, 12)[0], b.sample(rb_a.storage, 12)[0])
    with pytest.raises(ValueError, match="multiple of slice_len"):
        a.sample(rb_a.storage, 10)


@pytest.mark.parametrize("kind,opts", [("uniform", {}), ("per", {"beta_steps": 10}),
                                       ("tisb", {"mode": "pool"}), ("tisb", {"mode": "anchored"})])
def test_state_dict_round_trip(tmp_path, kind, opts):
    def make():
        return BUILDERS[kind](64, batch_size=8, slice_len=3, seed=11, **opts)

    rb = make()
    for e in range(12):                    # 12*7 = 84 rows > 64: the storage has wrapped
        rb.extend(episode(e, 7, neg_at=(3,) if e % 3 == 0 else ()))
    for _ in range(3):
        s = rb.sample()
        if kind == "per":
            rb.update_priority(s["index"], torch.rand(8) * 5)
    torch.save(rb.state_dict(), tmp_path / "rb.pt")
    expected = [rb.sample() for _ in range(4)]

    fresh = BUILDERS[kind](64, batch_size=8, slice_len=3, seed=999, **opts)
    fresh.load_state_dict(torch.load(tmp_path / "rb.pt", weights_only=True))
    assert len(fresh) == len(rb)
    got = [fresh.sample() for _ in range(4)]
    for e, g in zip(expected, got):
        assert torch.equal(e["index"], g["index"])
        assert torch.equal(e["next", "reward"], g["next", "reward"])
        if kind == "per":
            assert torch.equal(e["priority_weight"], g["priority_weight"])
    if kind == "per":
        assert torch.equal(rb.sampler.priorities, fresh.sampler.priorities)
        assert rb.sampler.beta == fresh.sampler.beta


def test_dumps_loads(tmp_path):
    rb = per_buffer(64, batch_size=4, slice_len=1, seed=0)
    rb.extend(episode(0, 20))
    rb.update_priority(torch.arange(5), torch.arange(5.0))
    rb.dumps(tmp_path / "rb")
    fresh = per_buffer(64, batch_size=4, slice_len=1, seed=0)
    fresh.loads(tmp_path / "rb")
    assert torch.equal(fresh.sampler.priorities, rb.sampler.priorities)
    assert len(fresh) == 20


def test_construction_errors():
    with pytest.raises(TypeError, match="alpha"):
        WindowSampler(3, alpha=0.6)
    with pytest.raises(ValueError, match=r"within \[0, 1\]"):
        TISBSampler(fraction=1.5)
    with pytest.raises(ValueError, match="weighting"):
        WindowSampler(3, weighting="tail")
    with pytest.raises(ValueError, match=">= 1"):
        uniform_buffer(10, 0)
    with pytest.raises(ValueError, match="exceeds the capacity"):
        uniform_buffer(2, 2, slice_len=3)


def test_uniform_and_tisb_draw_windows_alike_by_default():
    """One default weighting for every window sampler: TISB at f = 0 draws what the uniform buffer draws."""
    assert WindowSampler().weighting == TISBSampler().weighting == PrioritizedWindowSampler().weighting == "window"
    a, b = uniform_buffer(200, 8, seed=3), tisb_buffer(200, 8, seed=3, fraction=0.0, mode="anchored")
    for e in range(10):
        a.extend(episode(e, 4 + e))
        b.extend(episode(e, 4 + e))
    assert torch.equal(a.sample()["index"].sort().values, b.sample()["index"].sort().values)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("kind", ["uniform", "per", "tisb"])
def test_cuda_storage(kind):
    rb = BUILDERS[kind](100, batch_size=8, slice_len=3, device="cuda", seed=0)
    for e in range(5):
        rb.extend(episode(e, 9, neg_at=(4,)).to("cuda"))
    s = rb.sample()
    assert s.device.type == "cuda" and s.shape == (24,)
    check_windows(s.cpu(), 8, 3)
    if kind == "per":
        rb.update_priority(s["index"], torch.ones(8, device="cuda"))
