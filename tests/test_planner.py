"""MPPI planner: finds the optimum of a known reward, warm starts, batching, modes, determinism."""
import pytest
import torch
from tensordict import TensorDict

from modules import ModelConfig, MPPIPlanner, WorldModel

TINY = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_q=2, num_bins=0)
TARGET = torch.tensor([0.3, -0.6, 0.8])  # agent space [-1, 1]^3


class ToyModel(WorldModel):
    """Reward −3·‖a − a*‖² (per env a different a*), zero terminal value: the best first action is a*."""

    def __init__(self, targets):
        super().__init__(ModelConfig(**TINY))
        self.targets = targets  # [N, 3]

    def reward_logits(self, z, a):
        tgt = self.targets.view(-1, *([1] * (a.dim() - 2)), 3)
        return -3 * (a - tgt).pow(2).sum(-1, keepdim=True)

    def q(self, z, a, **kwargs):
        return torch.zeros(*a.shape[:-1], 1)


def _td(n, init=True):
    return TensorDict(observation=torch.randn(n, 10), is_init=torch.full((n, 1), init), batch_size=[n])


def test_planner_finds_known_optimum_per_env():
    targets = torch.stack([TARGET, -TARGET])
    planner = MPPIPlanner(ToyModel(targets), num_samples=256, num_elites=32, num_pi_trajs=8, iterations=6,
                          train_noise=0.0, seed=0)
    td = planner(_td(2))
    env_target = (targets + 1) / 2  # env box [0, 1]
    assert td["action"].shape == (2, 3)
    torch.testing.assert_close(td["action"], env_target, atol=0.15, rtol=0)  # one elite, sampled
    assert planner.prev_mean.shape == (2, 3, 3)  # the refitted mean is tight at a* for the first step
    torch.testing.assert_close(planner.prev_mean[:, 0], targets, atol=0.05, rtol=0)


def test_warm_start_only_after_the_first_step():
    planner = MPPIPlanner(ToyModel(TARGET[None]), num_samples=64, num_elites=8, num_pi_trajs=4, iterations=1,
                          seed=0)
    planner(_td(1))
    first = planner.prev_mean.clone()
    g = planner.generator.get_state()
    a_warm = planner(_td(1, init=False))["action"]
    planner.generator.set_state(g)
    planner.prev_mean = first
    a_cold = planner(_td(1, init=True))["action"]
    assert not torch.allclose(a_warm, a_cold)


def test_same_seed_same_actions_and_state_dict_restores_generator():
    wm = WorldModel(ModelConfig(**TINY))
    kw = dict(num_samples=32, num_elites=4, num_pi_trajs=4, iterations=2)
    p1, p2 = MPPIPlanner(wm, seed=3, **kw), MPPIPlanner(wm, seed=3, **kw)
    obs = _td(3)
    torch.testing.assert_close(p1(obs.clone())["action"], p2(obs.clone())["action"])
    state = p1.state_dict()
    a = p1(obs.clone())["action"]
    p2.load_state_dict(state)
    torch.testing.assert_close(p2(obs.clone())["action"], a)


def test_policy_only_mode_and_action_box():
    wm = WorldModel(ModelConfig(**TINY))
    planner = MPPIPlanner(wm, mpc=False)
    a = planner(_td(5))["action"]
    assert a.shape == (5, 3) and (a >= 0).all() and (a <= 1).all()
    planner.exploration = False
    obs = _td(5)
    torch.testing.assert_close(planner(obs.clone())["action"], planner(obs.clone())["action"])


def test_bad_settings_fail_clearly():
    wm = WorldModel(ModelConfig(**TINY))
    with pytest.raises(ValueError, match="num_pi_trajs"):
        MPPIPlanner(wm, num_samples=8, num_pi_trajs=8)
    with pytest.raises(ValueError, match="num_elites"):
        MPPIPlanner(wm, num_samples=8, num_pi_trajs=2, num_elites=9)
    with pytest.raises(ValueError, match="plan_value"):
        MPPIPlanner(wm, plan_value="max")


@pytest.mark.parametrize("mpc", [True, False])
def test_active_mask_gives_the_same_actions_to_the_active_envs(mpc):
    """Planning only for ``active`` envs draws every random number for all N, so the active envs' actions (and
    warm starts) equal those of a plan over all N; the inactive ones get a valid action."""
    def planner():
        torch.manual_seed(0)
        wm = WorldModel(ModelConfig(obs_dim=10, **{**TINY, "num_bins": 101}))
        return MPPIPlanner(wm, num_samples=64, num_elites=8, num_pi_trajs=4, iterations=3, mpc=mpc, seed=5)

    full, masked = planner(), planner()
    g = torch.Generator().manual_seed(1)
    active = torch.tensor([True, False, True, True, False, True])
    for t in range(5):
        # at t = 4 all envs are active again (the fast path); the re-activated ones start an episode, as in
        # evaluation, so their stale warm starts are not used
        init = torch.full((6, 1), t == 0) | (t == 4) & ~active.reshape(6, 1)
        td = TensorDict(observation=torch.randn(6, 10, generator=g), is_init=init, batch_size=[6])
        a_full = full(td.clone())["action"]
        mask = active if t < 4 else torch.ones(6, dtype=torch.bool)
        a_masked = masked(td.clone().set("active", mask.reshape(6, 1)))["action"]
        torch.testing.assert_close(a_masked[mask], a_full[mask], rtol=0, atol=1e-6)
        assert bool(((a_masked >= 0) & (a_masked <= 1)).all())
        if mpc:
            torch.testing.assert_close(masked.prev_mean[mask], full.prev_mean[mask], rtol=0, atol=1e-6)
    assert torch.equal(full.generator.get_state(), masked.generator.get_state())
