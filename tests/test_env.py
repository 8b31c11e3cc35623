"""The TorchRL environment: specs, seeding, resets, actions, variants, gymnasium view."""
import gymnasium
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import cellworld  # noqa: F401  (registers cellworld/BotEvade-v0)
from cellworld.config import BotEvadeConfig
from cellworld.env import BotEvadeEnv

torch.set_num_threads(1)


def _rollout(env, steps, seed=0, gen_seed=0):
    env.set_seed(seed)
    td = env.reset()
    g = torch.Generator().manual_seed(gen_seed)
    out = []
    for _ in range(steps):
        td["action"] = torch.rand(env.num_envs, env.action_spec.shape[-1], generator=g)
        nxt, td = env.step_and_maybe_reset(td)
        out.append(nxt["next"].clone())
    return torch.stack(out, 1)


@pytest.mark.parametrize("options", [{}, {"action": "discrete"}, {"observation": "full11"}, {"predator": False},
                                     {"episode_mode": "fixed_length"}, {"wait_action": False},
                                     {"visibility": "cell_table", "fov_deg": 180.0}, {"visibility": "original"}])
def test_check_env_specs(options):
    check_env_specs(BotEvadeEnv(num_envs=3, **options), seed=0)


def test_reset_observation_layout():
    env = BotEvadeEnv(num_envs=2)
    td = env.reset()
    obs = td["observation"]
    assert obs.shape == (2, 10)
    expect = torch.tensor([0.05, 0.5, 0.0, 0.0, 0.0, 0.0, 0.95, 0.0, 0.0, 0.0])
    torch.testing.assert_close(obs, expect.expand(2, 10), atol=1e-6, rtol=0)  # spawns are hidden from the start
    full = BotEvadeEnv(num_envs=2, observation="full11").reset()
    d = (full["prey_pose"][:, :2] - full["predator_pose"][:, :2]).norm(dim=-1)
    torch.testing.assert_close(full["observation"][:, 7], d, atol=1e-6, rtol=0)  # privileged true distance
    assert env.world.num_free == 295 and BotEvadeEnv(action="discrete").action_spec.n == 295


def test_same_seed_same_rollout_and_env_indices_differ():
    a = _rollout(BotEvadeEnv(num_envs=4), 40, seed=7)
    b = _rollout(BotEvadeEnv(num_envs=4), 40, seed=7)
    assert torch.equal(a["observation"], b["observation"])
    c = _rollout(BotEvadeEnv(num_envs=4), 40, seed=8)
    assert not torch.equal(a["observation"], c["observation"])
    env = BotEvadeEnv(num_envs=8)
    env.set_seed(3)
    spawns = env.reset()["predator_pose"][:, :2]
    assert len({tuple(p.tolist()) for p in spawns}) > 1  # independent streams per env index


def test_env_stream_does_not_depend_on_batch_size():
    """Env i of seed s draws the same numbers whatever the batch size (counter RNG keyed by (seed, i))."""
    big = BotEvadeEnv(num_envs=3)
    big.set_seed(5)
    small = BotEvadeEnv(num_envs=1)
    small.set_seed(5)
    assert torch.equal(big.reset()["predator_pose"][0], small.reset()["predator_pose"][0])
    act = torch.tensor([[0.3, 0.7, 0.0]])
    for _ in range(25):
        nb = big.step(TensorDict(action=act.expand(3, 3).clone(), batch_size=[3]))["next"]
        ns = small.step(TensorDict(action=act.clone(), batch_size=[1]))["next"]
        assert torch.equal(nb["observation"][0], ns["observation"][0])
        small_td, big_td = ns, nb
    assert torch.equal(big_td["predator_pose"][0], small_td["predator_pose"][0])


def test_straight_run_reaches_goal_in_six_steps_and_auto_resets():
    env = BotEvadeEnv(num_envs=2, predator=False)
    td = env.reset()
    for t in range(1, 7):
        td["action"] = torch.tensor([[1.0, 0.5, 0.0], [0.05, 0.5, 0.0]])
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
    assert nxt["terminated"][0].item() and nxt["reward"][0].item() == 1.0 and nxt["success"][0].item()
    assert not nxt["done"][1].item()
    # env 0 was reset in place, env 1 kept going
    assert td["observation"][0, 0].item() == pytest.approx(0.05)
    assert env.engine.state["steps"].tolist() == [0, 6]


def test_truncation_and_fixed_length_mode():
    env = BotEvadeEnv(num_envs=1, max_steps=5, predator=False)
    env.reset()
    for _ in range(5):
        nxt = env.step(TensorDict(action=torch.tensor([[0.05, 0.5, 1.0]]), batch_size=[1]))["next"]
    assert nxt["truncated"].item() and not nxt["terminated"].item()
    fixed = BotEvadeEnv(num_envs=1, max_steps=12, predator=False, episode_mode="fixed_length")
    fixed.reset()
    rewards = []
    for _ in range(12):
        nxt = fixed.step(TensorDict(action=torch.tensor([[1.0, 0.5, 0.0]]), batch_size=[1]))["next"]
        rewards.append(nxt["reward"].item())
        assert not nxt["terminated"].item()
    assert rewards[:5] == [0.0] * 5 and rewards[5:] == [1.0] * 7  # frozen at the goal, +1 per remaining step
    assert nxt["truncated"].item()


def test_wait_action_stays_near_current_cell():
    env = BotEvadeEnv(num_envs=1, predator=False)
    env.reset()
    for _ in range(3):
        nxt = env.step(TensorDict(action=torch.tensor([[0.2, 0.5, 0.0]]), batch_size=[1]))["next"]
    here = nxt["prey_pose"][0, :2].clone()
    for _ in range(8):
        nxt = env.step(TensorDict(action=torch.tensor([[0.9, 0.9, 1.0]]), batch_size=[1]))["next"]
    assert (nxt["prey_pose"][0, :2] - here).norm() < 0.1  # x, y ignored; stays within about a cell


@pytest.mark.parametrize("action, error", [
    (torch.rand(2, 2), ValueError), (torch.rand(2, 4), ValueError), (torch.ones(2, 3, dtype=torch.long), TypeError),
    (torch.full((2, 3), float("nan")), ValueError), (torch.full((2, 3), 1.5), ValueError)])
def test_bad_continuous_actions_raise(action, error):
    env = BotEvadeEnv(num_envs=2)
    env.reset()
    with pytest.raises(error):
        env.step(TensorDict(action=action, batch_size=[2]))


def test_bad_discrete_actions_and_clipping():
    env = BotEvadeEnv(num_envs=2, action="discrete")
    env.reset()
    with pytest.raises(ValueError, match=r"\[0, 295\)"):
        env.step(TensorDict(action=torch.tensor([0, 295]), batch_size=[2]))
    with pytest.raises(TypeError):
        env.step(TensorDict(action=torch.tensor([0.5, 1.0]), batch_size=[2]))
    clip = BotEvadeEnv(num_envs=1, invalid_action="clip", predator=False)
    clip.reset()
    nxt = clip.step(TensorDict(action=torch.tensor([[2.0, 0.5, -1.0]]), batch_size=[1]))["next"]
    assert nxt["prey_pose"][0, 0] > 0.05  # clipped to (1, 0.5, 0): ran towards the goal


def test_unknown_or_invalid_options():
    with pytest.raises(TypeError, match="valid options"):
        BotEvadeEnv(num_envs=1, wordl="21_05")
    with pytest.raises(ValueError, match="substeps"):
        BotEvadeEnv(num_envs=1, substeps=7)
    with pytest.raises(ValueError, match="list_worlds"):
        BotEvadeEnv(num_envs=1, world="no_such_world")
    with pytest.raises(ValueError):
        BotEvadeConfig(capture_radius=-1)


def test_capture_ends_episode_variant():
    env = BotEvadeEnv(num_envs=16, capture_ends_episode=True)
    data = _rollout(env, 120, seed=1)
    puffed = data["puffed"].squeeze(-1)
    term = data["terminated"].squeeze(-1)
    assert puffed.any()
    assert torch.equal(puffed & ~data["goal_reached"].squeeze(-1), term & ~data["goal_reached"].squeeze(-1))


def test_hidden_from_robot_wander_targets_are_hidden():
    env = BotEvadeEnv(num_envs=64, predator_wander="hidden_from_robot")
    eng = env.engine
    s = dict(eng.state)
    dest = eng._random_destination(s, torch.ones(64, dtype=torch.bool))
    robot_cell = eng.snap(s["pred_xy"])
    assert not eng.world.visibility[robot_cell, dest].any()
    assert not eng.world.occluded[dest].any()


def test_narrow_field_of_view_sees_less():
    wide = _rollout(BotEvadeEnv(num_envs=16), 60, seed=2)["predator_visible"].float().mean()
    narrow = _rollout(BotEvadeEnv(num_envs=16, fov_deg=60.0), 60, seed=2)["predator_visible"].float().mean()
    assert narrow < wide


def test_random_policy_statistics_inside_original_ranges():
    """Uniform random 2-D destinations, 300-step episodes (as the original's recordings): puffs per episode,
    predator-visible share and goal rate fall inside what the original showed (43–74 puffs, mean ≈ 55;
    visible on ≈ 71–79 % of steps; 0 goals). See docs/ENVIRONMENT.md for the remaining difference."""
    env = BotEvadeEnv(num_envs=48, wait_action=False)
    env.set_seed(11)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    visible = torch.zeros(48)
    for _ in range(300):
        td["action"] = torch.rand(48, 2, generator=g)
        td = env.step(td)["next"]
        visible += td["predator_visible"].squeeze(-1).float()
    live = ~td["goal_reached"].squeeze(-1)
    puffs = td["puff_count"].squeeze(-1)[live].float()
    assert 43 <= puffs.mean() <= 74
    assert 0.71 <= (visible[live] / 300).mean() <= 0.80
    assert td["goal_reached"].float().mean() < 0.1


def test_state_dict_round_trip_continues_identically():
    env = BotEvadeEnv(num_envs=3)
    _rollout(env, 10, seed=4)
    sd = env.state_dict()
    assert "sim.prey_xy" in sd and "sim.rng_counter" in sd
    act = TensorDict(action=torch.rand(3, 3, generator=torch.Generator().manual_seed(1)), batch_size=[3])
    first = env.step(act.clone())["next"]
    env.load_state_dict(sd)
    again = env.step(act.clone())["next"]
    assert torch.equal(first["observation"], again["observation"])
    other = BotEvadeEnv(num_envs=3)
    other.load_state_dict(sd)  # a fresh env continues the same episode
    assert torch.equal(other.step(act.clone())["next"]["observation"], first["observation"])


def test_load_state_dict_rejects_incomplete_simulator_state():
    sd = BotEvadeEnv(num_envs=2).state_dict()
    del sd["sim.steps"]
    with pytest.raises(RuntimeError, match="simulator state keys differ"):
        BotEvadeEnv(num_envs=2).load_state_dict(sd)


def test_render_frame():
    env = BotEvadeEnv(num_envs=2)
    env.reset()
    frame = env.render(1, width=400)
    assert frame.shape == (346, 400, 3) and frame.dtype.name == "uint8"


@pytest.mark.parametrize("options", [{}, {"action": "discrete"}])
def test_gymnasium_checker(options):
    env = gymnasium.make("cellworld/BotEvade-v0", world="21_05", render_mode="rgb_array", **options)
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert obs.shape == (10,) and "puff_count" in info
    obs2, *_ = env.step(env.action_space.sample())
    assert obs2.dtype.name == "float32"
    assert env.render().shape[-1] == 3


def test_original_visibility_is_the_same_batched_and_one_by_one():
    env = BotEvadeEnv(num_envs=24, visibility="original")
    data = _rollout(env, 12, seed=5)
    eng = env.engine
    s = eng.state
    from cellworld.engine import body_vertices
    verts = body_vertices(s["pred_xy"], s["pred_heading"], eng.robot_body)
    batched = eng._original_visibility.visible(s["prey_xy"], verts)
    single = torch.cat([eng._original_visibility.visible(s["prey_xy"][i:i + 1], verts[i:i + 1]) for i in range(24)])
    assert torch.equal(batched, single)
    agree = (batched == BotEvadeEnv(num_envs=24).engine.predator_visible(
        s["prey_xy"], s["pred_xy"], s["pred_heading"], s["prey_heading"])).float().mean()
    assert agree > 0.8 and data["predator_visible"].any()  # and it mostly agrees with true line of sight
