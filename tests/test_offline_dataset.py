"""replay.offline: mouse episodes and agent rollouts → offline-RL transitions."""
from __future__ import annotations

import pytest
import torch

from cellworld.mouse import load_mouse
from cellworld import BotEvadeEnv
from cellworld.trajectory import record_episodes
from cellworld.world import World
from buffers import per_buffer, tisb_buffer, uniform_buffer
from replay.offline import build_offline_dataset, cell_view

BUILDERS = {"uniform": uniform_buffer, "per": per_buffer, "tisb": tisb_buffer}


def test_shipped_mouse_episodes_become_transitions():
    data = build_offline_dataset(None)
    traj = load_mouse(None)
    assert data.shape[0] == int(traj.length.sum())  # one transition per step
    assert data["observation"].shape[-1] == 11 and data["next", "observation"].shape[-1] == 11
    assert data["action"].dtype == torch.int64
    assert bool(((data["action"] >= 0) & (data["action"] < 295)).all())
    assert int(data["next", "terminated"].sum()) == int(traj["goal_reached"].any(1).sum())
    assert torch.equal(data["episode"].unique(), torch.arange(traj.num_episodes))
    # the action is the free cell of the next position (the next observation's prey x, y)
    w = World.load("21_05")
    nxt = w.action_of_cell[w.snap(data["next", "observation"][:, :2].double(), exact=True)]
    assert (nxt == data["action"]).float().mean() == 1.0
    ten = build_offline_dataset(None, observation="paper10")
    assert torch.equal(ten["observation"], torch.cat([data["observation"][:, :7], data["observation"][:, 8:]], -1))


def _scripted(td):
    n = td.batch_size[0]
    td.set("action", torch.tensor([[0.9, 0.5, 0.0]]).expand(n, 3).clone())
    return td


def test_rollouts_get_the_mouse_data_view(tmp_path):
    """A rollout's 11-field view equals the env's full11 observation except field 7, which follows the mouse rule:
    the env's (privileged) distance while the predator is visible outside the cool-down, 1 while it is hidden."""
    ten = record_episodes(BotEvadeEnv(2, max_steps=40), _scripted, 3, seed=5)
    eleven = record_episodes(BotEvadeEnv(2, max_steps=40, observation="full11"), _scripted, 3, seed=5)
    view = cell_view(ten)["observation_full11"]
    env11, mask = eleven["observation"], ten.mask
    others = [i for i in range(11) if i != 7]
    torch.testing.assert_close(view[..., others], env11[..., others])
    visible, cool = ten["predator_visible"], env11[..., 9] > 0
    assert bool(visible[mask].any()) and bool((~visible[mask]).any())
    torch.testing.assert_close(view[..., 7][mask & visible & ~cool], env11[..., 7][mask & visible & ~cool],
                               atol=1e-5, rtol=0)
    assert bool((view[..., 7][mask & ~visible] == 1).all())
    path = ten.save(tmp_path / "run.traj.pt")
    data = build_offline_dataset([path, path])
    assert data.shape[0] == 2 * int(ten.length.sum())
    assert data["episode"].max() == 2 * ten.num_episodes - 1  # ids stay unique across sources


def test_dataset_feeds_the_replay_buffers():
    data = build_offline_dataset(None)
    for kind in ("uniform", "per", "tisb"):
        rb = BUILDERS[kind](data.shape[0], 16, slice_len=1, seed=0)
        rb.extend(data)
        assert rb.sample().shape[0] == 16


def test_bad_input_is_reported(tmp_path):
    with pytest.raises(FileNotFoundError):
        build_offline_dataset([tmp_path / "missing.json"])
    with pytest.raises(ValueError, match="observation"):
        build_offline_dataset(None, observation="twelve")


def test_data_config_builds_the_dataset_through_its_target(tmp_path):
    """``data=mice`` names ``build_offline_dataset`` in ``_target_``; ``make_dataset`` adds the env's layout."""
    import pathlib

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import training  # noqa: F401  (registers the schemas)
    from training.setup import make_dataset

    conf = pathlib.Path(__file__).resolve().parents[1] / "conf"
    episode = sorted((pathlib.Path(build_offline_dataset.__code__.co_filename).resolve().parents[1] / "cellworld" / "data" / "mice")
                     .glob("*.json*"))[0]
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=[
            "agent=iql", "data=mice", f"data.paths=[{episode}]"]), resolve=True, enum_to_str=True)
    assert cfg["data"]["_target_"] == "replay.offline.build_offline_dataset"
    data = make_dataset(cfg, "cpu")
    expected = build_offline_dataset([episode], observation=cfg["env"]["observation"])
    assert data.shape == expected.shape and torch.equal(data["action"], expected["action"])
