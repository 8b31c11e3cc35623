"""The shared trajectory format and record_episodes."""
import pathlib

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cellworld import BotEvadeEnv
from cellworld.trajectory import Trajectories, from_episodes, record_episodes

GOAL_ACTION = torch.tensor([1.0, 0.5, 0.0])


def straight(n):
    def policy(td):
        td.set("action", GOAL_ACTION.expand(n, 3).clone())
        return td
    return policy


@pytest.fixture(scope="module")
def rollout():
    env = BotEvadeEnv(num_envs=3)
    seen = []

    def policy(td):
        seen.append(td.get("is_init").clone())
        td.set("action", GOAL_ACTION.expand(3, 3).clone())
        return td
    tr = record_episodes(env, policy, 5, seed=4, condition="straight", source="scripted")
    return tr, seen


def test_layout_and_masks(rollout):
    tr, _ = rollout
    e, t = len(tr), tr.horizon
    assert e == 5 and t == int(tr.length.max()) + 1
    for key, shape in {"prey_pose": (e, t, 3), "predator_pose": (e, t, 3), "observation": (e, t, 10),
                       "action": (e, t, 3), "reward": (e, t), "mask": (e, t), "done": (e, t),
                       "predator_visible": (e, t), "puffed": (e, t), "goal_reached": (e, t)}.items():
        assert tuple(tr[key].shape) == shape, key
    ar = torch.arange(t)
    assert torch.equal(tr.mask, ar <= tr.length.unsqueeze(1))
    assert torch.equal(tr["done"], ar == tr.length.unsqueeze(1))
    # the straight run reaches the goal at its last state; reward +1 there, nothing at t = 0
    last = tr["goal_reached"].gather(1, tr.length.unsqueeze(1)).squeeze(1)
    assert bool(last.all())
    assert bool((tr["reward"][:, 0] == 0).all())
    assert torch.allclose(tr["prey_pose"][:, 0, :2], torch.tensor([0.05, 0.5]).expand(e, 2))
    # observation fields 0-2 are the prey pose
    m = tr.mask
    assert torch.allclose(tr["observation"][..., :2][m], tr["prey_pose"][..., :2][m])
    assert tr.meta["condition"] == "straight" and tr.meta["source"] == "scripted" and tr.meta["world"] == "21_05"
    assert tr.units() == ["4"] * 5 and tr["seed"].tolist() == [4] * 5


def test_order_and_is_init(rollout):
    tr, seen = rollout
    starts = [(i["start_step"], i["env_index"]) for i in tr.meta["episodes"]]
    assert starts == sorted(starts)
    assert starts[:3] == [(0, 0), (0, 1), (0, 2)]
    assert tr["env_index"].tolist() == [s[1] for s in starts]
    assert bool(seen[0].all())
    # is_init is True exactly on the first step of every episode
    for s, i in starts:
        assert bool(seen[s][i])
    assert int(torch.stack(seen).sum()) >= 5


def test_deterministic_and_roundtrip(rollout, tmp_path):
    tr, _ = rollout
    again = record_episodes(BotEvadeEnv(num_envs=3), straight(3), 5, seed=4, condition="straight")
    assert torch.equal(tr["prey_pose"], again["prey_pose"])
    assert torch.equal(tr["predator_pose"], again["predator_pose"])
    path = tr.save(tmp_path / "x.traj.pt")
    back = Trajectories.load(path)
    for k in tr.steps.keys():  # noqa: SIM118 - iterating a TensorDict walks its batch dim
        assert torch.equal(tr[k], back[k]), k
    assert back.meta == tr.meta
    both = Trajectories.cat([tr, back])
    assert len(both) == 10 and both.horizon == tr.horizon
    sub = both.select([0, 7])
    assert len(sub) == 2 and sub.meta["episodes"][1] == both.meta["episodes"][7]


def test_load_rejects_other_files(tmp_path):
    p = tmp_path / "bad.traj.pt"
    torch.save({"format": "something else"}, p)
    with pytest.raises(ValueError, match="not a micebench.trajectories"):
        Trajectories.load(p)
    q = tmp_path / "junk.traj.pt"
    q.write_text("not a torch file")
    with pytest.raises(ValueError, match="not a readable"):
        Trajectories.load(q)


def test_from_episodes_pads():
    eps = [{"prey_pose": torch.zeros(n + 1, 3), "predator_pose": torch.zeros(n + 1, 3),
            "predator_visible": torch.zeros(n + 1, dtype=torch.bool), "puffed": torch.zeros(n + 1, dtype=torch.bool),
            "goal_reached": torch.zeros(n + 1, dtype=torch.bool), "observation": torch.ones(n + 1, 10),
            "action": torch.zeros(n + 1, dtype=torch.long), "reward": torch.zeros(n + 1)} for n in (2, 5)]
    tr = from_episodes(eps, {"source": "test"})
    assert tr.length.tolist() == [2, 5] and tr.horizon == 6
    assert tr["action"][0, 3:].tolist() == [-1, -1, -1]
    assert float(tr["observation"][0, 3:].abs().sum()) == 0.0


def test_policy_must_write_action():
    with pytest.raises(KeyError, match="action"):
        record_episodes(BotEvadeEnv(num_envs=2), lambda td: td, 1)


def _saved(tmp_path, rollout, **edit):
    """The rollout as a version-1 file (every tensor whole, still readable) with blob entries replaced
    (``tensors__key=value`` edits a tensor): the checks run on what a compact file decodes to as well."""
    tr, _ = rollout
    p = tmp_path / "r.traj.pt"
    blob = tr.blob()
    for k, v in edit.items():
        group, _, key = k.partition("__")
        if key:
            blob[group][key] = v
        else:
            blob[group] = v
    torch.save(blob, p)
    return p


def _nan_prey(tr):
    pose = tr["prey_pose"].clone()
    pose[1, 2, 0] = float("nan")
    return pose


@pytest.mark.parametrize("edit, match", [
    (lambda tr: {"tensors__prey_pose": _nan_prey(tr)}, "'prey_pose' has NaN or infinite values in episode 1"),
    (lambda tr: {"tensors__reward": tr["reward"].clone().fill_(float("inf"))}, "'reward' has NaN"),
    (lambda tr: {"tensors__prey_pose": tr["prey_pose"][:, :-1]}, "leading shape"),
    (lambda tr: {"tensors__observation": "x"}, "must be a tensor"),
    (lambda tr: {"episode_tensors__length": tr.length + 100}, "episode lengths"),
    (lambda tr: {"tensors__mask": ~tr.mask}, "'mask' does not match"),
    (lambda tr: {"batch_size": [5, -1]}, "batch_size"),
    (lambda tr: {"batch_size": "5x4"}, "batch_size"),
    (lambda tr: {"meta": [1]}, "'meta' must be a dict"),
    (lambda tr: {"version": 99}, "version"),
])
def test_load_validates_shapes_and_values(tmp_path, rollout, edit, match):
    p = _saved(tmp_path, rollout, **edit(rollout[0]))
    with pytest.raises(ValueError, match=match) as err:
        Trajectories.load(p)
    assert str(p) in str(err.value)


def test_analyze_fails_on_nan_poses(tmp_path, rollout):
    import subprocess
    import sys

    p = _saved(tmp_path, rollout, tensors__prey_pose=_nan_prey(rollout[0]))
    cmd = [sys.executable, "-m", "analysis.analyze", f"inputs=[{p}]", "mouse.enabled=false", "progress=false",
           f"hydra.run.dir={tmp_path / 'report'}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=pathlib.Path(__file__).parents[1])
    assert res.returncode != 0 and "NaN" in res.stderr and not (tmp_path / "report" / "metrics.json").exists()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["prey_pose", "predator_pose", "observation", "reward", "mask", "length"]),
       value=st.sampled_from([float("nan"), float("inf"), -1.0, 1e30, 0.0, 7.0]), where=st.integers(0, 10 ** 6))
def test_fuzz_corrupted_trajectory_files(tmp_path, rollout, key, value, where):
    """Any single edited value either loads into a consistent object or raises ValueError naming the file."""
    tr, _ = rollout
    group = "episode_tensors" if key == "length" else "tensors"
    t = tr[key].clone()
    flat = t.reshape(-1)
    if t.dtype == torch.bool:
        value = bool(value)
    elif not t.dtype.is_floating_point:
        value = int(value) if abs(value) < 2 ** 62 else -1
    flat[where % flat.numel()] = value
    p = _saved(tmp_path, rollout, **{f"{group}__{key}": t})
    try:
        back = Trajectories.load(p)
    except ValueError as e:
        assert str(p) in str(e)
        return
    m = back.mask
    assert bool(torch.isfinite(back["prey_pose"][m]).all()) and bool((back.length < back.horizon).all())


def test_planner_skips_finished_envs_with_the_same_episodes():
    """record_episodes marks envs whose episode is not recorded as inactive; the planner then skips them, and the
    recorded episodes are exactly those of a planner that plans for every env."""
    from modules import ModelConfig, MPPIPlanner, WorldModel

    def run(use_mask: bool):
        torch.manual_seed(0)
        wm = WorldModel(ModelConfig(obs_dim=10, latent_dim=16, enc_dim=32, mlp_dim=32, num_q=2), 0.0, 1.0)
        planner = MPPIPlanner(wm, num_samples=32, num_elites=4, num_pi_trajs=2, iterations=2, seed=1)
        planner.exploration = False
        seen = []

        def policy(td):
            seen.append(int(td["active"].sum()))
            return planner(td if use_mask else td.exclude("active"))

        env = BotEvadeEnv(num_envs=3, max_steps=12, episode_mode="terminate")
        return record_episodes(env, policy, 5, seed=2), seen

    (masked, seen), (full, _) = run(True), run(False)
    assert min(seen) < 3  # some steps planned for fewer envs
    assert torch.equal(masked.length, full.length)
    for key in ("prey_pose", "action", "reward"):
        torch.testing.assert_close(masked[key], full[key], rtol=0, atol=1e-6)
