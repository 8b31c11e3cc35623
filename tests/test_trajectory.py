"""The shared trajectory format and record_episodes."""
import pytest
import torch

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
