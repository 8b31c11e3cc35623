"""SMiRL transform: torchrl spec check, the bonus equals the Gaussian log-likelihood computed by hand, per-env
(partial) resets clear the density, replace mode, clipping, the augmented observation."""
import math

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from cellworld import BotEvadeEnv
from replay import SMiRLTransform

N, T = 4, 12


def make(**kw):
    return TransformedEnv(BotEvadeEnv(num_envs=N), SMiRLTransform(**kw))


def rollout(env, seed=0):
    env.set_seed(seed)
    actions = torch.rand(T, N, 3, generator=torch.Generator().manual_seed(seed))
    step = {"t": 0}

    def policy(td):
        td.set("action", actions[step["t"]])
        step["t"] += 1
        return td

    return env.rollout(T, policy, break_when_any_done=False)


def test_check_env_specs_and_wider_observation():
    env = make()
    check_env_specs(env, seed=0)
    assert env.observation_spec["observation"].shape == (N, 10 + 2 * 2 + 1)
    assert env.observation_spec["smirl_reward"].shape == (N, 1)
    env4 = make(dims=(0, 1, 3, 4), augment=True)
    assert env4.observation_spec["observation"].shape == (N, 10 + 4 * 2 + 1)
    with pytest.raises(ValueError, match="out of range"):
        _ = make(dims=(0, 12)).observation_spec   # raised when the spec is built


def hand_log_p(xs, std_floor=0.01):
    """r_s(t) = log N(x_{t+1}; mean/std of x_0..x_t) by a plain loop; xs [T+1, d] float64."""
    out = []
    for t in range(len(xs) - 1):
        hist = xs[: t + 1]
        mean = hist.mean(0)
        std = hist.std(0, unbiased=False).clamp_min(std_floor)
        x = xs[t + 1]
        lp = sum(-0.5 * ((x[k] - mean[k]) / std[k]) ** 2 - math.log(std[k]) - 0.5 * math.log(2 * math.pi)
                 for k in range(len(x)))
        out.append(max(-300.0, min(300.0, float(lp))))
    return torch.tensor(out, dtype=torch.float64)


def test_bonus_equals_hand_computed_gaussian_log_likelihood():
    coef = 0.05
    td = rollout(make(coef=coef))
    base = rollout(BotEvadeEnv(num_envs=N))                   # same seed and actions, no transform
    assert not td["next", "done"][:, :-1].any(), "an episode ended inside the test window"
    obs = td["observation"][..., :10]
    assert torch.equal(obs, base["observation"])                 # the first 10 dims are the raw observation
    for i in range(N):
        xs = torch.cat([obs[i, :, :2], td["next", "observation"][i, -1:, :2]]).double()
        expect = hand_log_p(xs)
        got = td["next", "smirl_reward"][i, :, 0].double()
        assert torch.allclose(got, expect, atol=1e-3, rtol=1e-5), (got, expect)
    r = td["next", "reward"]
    assert torch.allclose(r, base["next", "reward"] + coef * td["next", "smirl_reward"], atol=1e-5)
    # augmented part: mean, std of x_0..x_t and t/300
    i, t = 2, 5
    hist = obs[i, : t + 1, :2].double()
    aug = td["observation"][i, t, 10:]
    assert torch.allclose(aug[:2].double(), hist.mean(0), atol=1e-5)
    assert torch.allclose(aug[2:4].double(), hist.std(0, unbiased=False).clamp_min(0.01), atol=1e-5)
    assert aug[4].item() == pytest.approx(t / 300)


def test_replace_mode_and_clip():
    td = rollout(make(coef=2.0, mode="replace", clip=1.5))
    r_s = td["next", "smirl_reward"]
    assert r_s.abs().max() <= 1.5 + 1e-6
    assert torch.allclose(td["next", "reward"], 2.0 * r_s)


def test_partial_reset_clears_density_of_that_env_only():
    env = make(max_steps=100)
    td = rollout(env)
    tr = env.transform
    before_count, before_sum = tr.count.clone(), tr.sum.clone()
    assert (before_count == T + 1).all()
    reset = torch.zeros(N, 1, dtype=torch.bool)
    reset[1] = True
    out = env.reset(td[:, -1]["next"].clone().set("_reset", reset))
    assert tr.count[1].item() == 1 and tr.t[1].item() == 0
    assert torch.equal(tr.count[[0, 2, 3]], before_count[[0, 2, 3]])
    assert torch.equal(tr.sum[[0, 2, 3]], before_sum[[0, 2, 3]])
    o = out["observation"]
    assert torch.allclose(o[1, 10:12], o[1, :2])                  # density = the reset state only
    assert torch.allclose(o[1, 12:14], torch.full((2,), 0.01))    # std floor
    assert o[1, 14].item() == 0 and o[0, 14].item() == pytest.approx(T / 100)
    # full reset clears everything
    env.reset()
    assert (tr.count == 1).all() and (tr.t == 0).all()


def test_bad_options():
    with pytest.raises(ValueError, match="mode"):
        SMiRLTransform(mode="add")
    with pytest.raises(ValueError, match="dims"):
        SMiRLTransform(dims=(0, 0))
    with pytest.raises(ValueError, match="std_floor"):
        SMiRLTransform(std_floor=0)


def test_density_state_round_trips_through_state_dict():
    from torchrl.envs import TransformedEnv

    from cellworld import BotEvadeEnv
    from replay import SMiRLTransform

    env = TransformedEnv(BotEvadeEnv(num_envs=2), SMiRLTransform())
    env.set_seed(0)
    td = env.reset()
    td["action"] = torch.full((2, 3), 0.7)
    env.step(td)
    state = env.transform.state_dict()
    other = SMiRLTransform()
    other.load_state_dict(state)
    for k in ("count", "sum", "sumsq", "t"):
        torch.testing.assert_close(getattr(other, k), getattr(env.transform, k))
