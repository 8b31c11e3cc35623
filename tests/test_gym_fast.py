"""The gymnasium view's fast path (the C kernel called directly) against its TorchRL path: bit-identical
trajectories (observations, rewards, terminated / truncated, info) for the same seeds and actions, and the same
errors for bad actions."""
import gymnasium
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from cellworld.engine import GOAL_XY
from cellworld.env import BotEvadeEnv
from cellworld.gym_env import BotEvadeGymEnv

OPTIONS = [
    {"max_steps": 60},
    {},
    {"action": "discrete"},
    {"observation": "full11", "max_steps": 25},
    {"wait_action": False, "invalid_action": "clip"},
    {"action": "discrete", "invalid_action": "clip", "max_steps": 60},
    {"capture_ends_episode": True},
    {"episode_mode": "fixed_length", "max_steps": 40},
    {"predator": False, "max_steps": 30},
]


def _actions(env: BotEvadeGymEnv, steps: int, seed: int) -> list:
    """Blocks of random actions and of runs to the goal; out-of-range ones where the env clips them."""
    rng = np.random.default_rng(seed)
    cfg = env.env.config
    clip = cfg.invalid_action == "clip"
    if cfg.action == "discrete":
        w = env.env.world
        goal = int((w.centres[w.free_ids] - torch.tensor(GOAL_XY)).norm(dim=-1).argmin())
        n = w.num_free
        pick = [lambda: int(rng.integers(-3, n + 3) if clip else rng.integers(0, n)),
                lambda: goal, lambda: np.int64(rng.integers(0, n)), lambda: float(rng.integers(0, n))]
    else:
        dim = 3 if cfg.wait_action else 2
        lo, hi = (-0.3, 1.3) if clip else (0.0, 1.0)
        to_goal = np.array([1.0, 0.5, 0.0][:dim], dtype=np.float32)
        pick = [lambda: rng.uniform(lo, hi, dim).astype(np.float32), lambda: to_goal,
                lambda: rng.uniform(0, 1, dim).tolist(), lambda: rng.uniform(0, 1, dim)]  # list, float64
    out = []
    while len(out) < steps:
        kind = int(rng.choice(4, p=[0.5, 0.3, 0.1, 0.1]))
        out += [pick[kind]() for _ in range(int(rng.integers(5, 40)))]
    return out[:steps]


def _trajectory(fast: bool, options: dict, steps: int = 700, seed: int = 3) -> list:
    """(obs, info) of each reset and (obs, reward, terminated, truncated, info) of each step; every other
    episode is stepped twice more after its end before the reset, every third reset is seeded."""
    env = BotEvadeGymEnv(fast=fast, **options)
    assert env.fast is fast
    actions = _actions(env, steps, seed)
    out, episodes, extra = [env.reset(seed=seed)], 0, 0
    for a in actions:
        out.append(env.step(a))
        if extra:
            extra -= 1
            if not extra:
                out.append(env.reset())
        elif out[-1][2] or out[-1][3]:
            episodes += 1
            if episodes % 2:
                extra = 2
            else:
                out.append(env.reset(seed=seed + episodes) if episodes % 3 == 0 else env.reset())
    return out


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b)):
        assert len(x) == len(y), i
        for u, v in zip(x, y):
            if isinstance(u, np.ndarray):
                assert u.dtype == v.dtype and u.shape == v.shape and np.array_equal(u, v), (i, u, v)
            else:
                assert type(u) is type(v) and u == v, (i, u, v)


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "default")
def test_fast_path_trajectory_is_bit_identical(options):
    fast, slow = _trajectory(True, options), _trajectory(False, options)
    _assert_same(fast, slow)
    steps = [r for r in fast if len(r) == 5]
    assert any(r[2] or r[3] for r in steps)  # episodes end in every configuration
    if options == {"max_steps": 60}:  # this run covers the goal, puffs, truncation and steps after the end
        assert any(r[2] and r[4]["is_success"] for r in steps)
        assert any(r[4]["cost"] for r in steps)
        assert any(r[3] for r in steps)
        assert any(r[1] == 0.0 and r[2] and r[4]["is_success"] for r in steps)  # stepped past the goal


def test_observations_are_fresh_arrays():
    env = BotEvadeGymEnv()
    obs0, _ = env.reset(seed=0)
    keep = obs0.copy()
    obs1 = env.step(np.array([0.9, 0.5, 0.0], np.float32))[0]
    assert np.array_equal(obs0, keep) and not np.shares_memory(obs0, obs1)
    obs1[:] = 7.0  # a caller writing into an observation changes nothing in the env
    assert not np.array_equal(env.step(np.array([0.9, 0.5, 0.0], np.float32))[0], obs1)


BAD_CONTINUOUS = [[0.5, float("nan"), 0.0], [1.5, 0.5, 0.0], [-0.1, 0.5, 0.0], [0.5, 0.5], [[0.1, 0.2, 0.3, 0.4]],
                  0.5, "abc", []]
BAD_DISCRETE = [3.7, True, "3", float("nan"), [1, 2], np.array([2.5]), 295, -1, 10 ** 30, np.int64(2 ** 62)]


@pytest.mark.parametrize("options,actions", [({}, BAD_CONTINUOUS), ({"action": "discrete"}, BAD_DISCRETE)])
def test_bad_actions_raise_the_same_errors_and_change_nothing(options, actions):
    envs = [BotEvadeGymEnv(fast=f, **options) for f in (True, False)]
    good = 5 if options else np.array([0.6, 0.4, 0.0], np.float32)
    for env in envs:
        env.reset(seed=1)
    for bad in actions:
        errors = []
        for env in envs:
            with pytest.raises((ValueError, TypeError)) as err:
                env.step(bad)
            errors.append((type(err.value), str(err.value)))
        assert errors[0] == errors[1], bad
        _assert_same([envs[0].step(good)], [envs[1].step(good)])  # neither env moved on the bad action


def test_clear_errors_on_the_fast_path():
    env = BotEvadeGymEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step([0.5, float("nan"), 0.0])
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\]"):
        env.step([1.5, 0.5, 0.0])
    with pytest.raises(ValueError, match=r"shape \(1, 3\)"):
        env.step([0.5, 0.5])
    env = BotEvadeGymEnv(action="discrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"must be in \[0, 295\)"):
        env.step(295)
    with pytest.raises(ValueError, match="integer free-cell index"):
        env.step(2.5)


def test_fast_path_follows_a_restored_checkpoint():
    """load_state_dict replaces the simulator's state tensors; the fast path re-binds the kernel to them."""
    rng = np.random.default_rng(0)
    acts = list(rng.random((80, 3)).astype(np.float32))
    source = BotEvadeGymEnv()
    source.reset(seed=4)
    for a in acts[:30]:
        source.step(a)
    sd = source.env.state_dict()
    runs = []
    for fast in (True, False):
        env = BotEvadeGymEnv(fast=fast)
        env.reset(seed=9)
        env.step(acts[0])
        env.env.load_state_dict(sd)
        runs.append([env.step(a) for a in acts[30:]])
    _assert_same(runs[0], runs[1])
    _assert_same(runs[0], [source.step(a) for a in acts[30:]])


def test_which_path_runs():
    assert gymnasium.make("cellworld/BotEvade-v0").unwrapped.fast
    assert not gymnasium.make("cellworld/BotEvade-v0", fast=False).unwrapped.fast
    assert not BotEvadeGymEnv(backend="torch").fast  # no C kernel: the TorchRL path
    with pytest.raises(TypeError, match="fast must be True or False"):
        BotEvadeGymEnv(fast="yes")


def test_torchrl_single_env_keeps_specs_and_type_checks():
    """BotEvadeEnv skips TorchRL's output post-processing (nothing to complete); check_env_specs still passes and
    with run_type_checks the checked rollout is the same."""
    check_env_specs(BotEvadeEnv(num_envs=1), seed=0)
    rollouts = []
    for checks in (False, True):
        env = BotEvadeEnv(num_envs=1, max_steps=20)
        env.run_type_checks = checks
        env.set_seed(0)
        g = torch.Generator().manual_seed(0)
        rollouts.append(env.rollout(60, lambda td: td.set("action", torch.rand(1, 3, generator=g)),
                                    break_when_any_done=False))
    assert set(rollouts[0].keys(True, True)) == set(rollouts[1].keys(True, True))
    assert (rollouts[0] == rollouts[1]).all()
    assert bool(rollouts[0]["next", "truncated"].any())
