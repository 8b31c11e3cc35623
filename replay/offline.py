"""Offline-RL datasets: mouse episodes and agent rollouts → one TensorDict of transitions (TorchRL's TED layout).

    data = build_offline_dataset(None)                         # the shipped mouse episodes, 11-field observations
    data = build_offline_dataset(["mice/", "run/rollouts.traj.pt"], observation="paper10")
    rb = window_buffer(WindowSampler(1), len(data), 256, seed=0); rb.extend(data)

Every source becomes the same discrete-cell view (docs/PAPER.md §Offline RL): the action of state t is the free cell
(index 0…F−1, F = 295 in 21_05) of the prey's position at t+1, so mice, continuous agents and discrete agents
share one action space; rewards are −1 per puff and +1 at the goal. Keys (batch [N], N = Σ episode lengths):
``observation`` [N, 10|11], ``action`` [N] int64, ``action_centre`` [N, 2] (the cell centre, for continuous
methods), ``episode`` (a global id, unique across sources), ``step``, ``done``/``terminated``/``truncated``
[N, 1] (False) and ``next``: ``observation``, ``reward``, ``done``, ``terminated`` (goal), ``truncated``.
Rows are grouped episode by episode, so the window samplers of :mod:`replay` (uniform, PER, TISB) work on them.
"""
from __future__ import annotations

import pathlib

import torch
from tensordict import TensorDict

from cellworld import geometry as geo
from cellworld.env import paper10_from_full11
from cellworld.trajectory import Trajectories
from cellworld.world import World

LAYOUTS = ("paper10", "full11")


def cell_view(traj: Trajectories) -> Trajectories:
    """An agent rollout with the mouse data's discrete-cell view: ``action`` = free-cell index of the next prey
    position, ``observation`` in the 10-field and ``observation_full11`` in the 11-field layout.

    Field 7 of the 11 (predator–prey distance) follows the mouse converter (docs/PAPER.md §Offline RL): the distance
    to the shown predator while it is visible, 1 while it is hidden. (The env's own ``full11`` observation gives the
    privileged true distance even when the predator is hidden; a model fitted on mouse data never saw that.)
    """
    if "observation_full11" in traj.steps.keys():
        return traj
    world = World.load(traj.meta.get("world", "21_05"))
    obs = traj["observation"]
    layout = traj.meta.get("observation_layout", "paper10" if obs.shape[-1] == 10 else "full11")
    o10 = paper10_from_full11(obs) if layout == "full11" else obs
    prey, shown = o10[..., :2], o10[..., 3:5]
    visible = (o10[..., 3:6] != 0).any(-1, keepdim=True)
    pp = torch.where(visible, (shown - prey).norm(dim=-1, keepdim=True), torch.ones_like(o10[..., :1]))
    o11 = torch.cat([o10[..., :7], pp, o10[..., 7:]], -1)
    xy = traj["prey_pose"][..., :2].to(torch.float64)
    cell = geo.nearest_centre(xy.reshape(-1, 2), world.centres[world.free_ids].to(torch.float64)).reshape(xy.shape[:-1])
    action = torch.cat([cell[:, 1:], torch.full_like(cell[:, :1], -1)], 1)
    action = torch.where(traj.mask & ~traj["done"], action, torch.full_like(action, -1))
    data = traj.steps.clone()
    data.set("observation", o10)
    data.set("observation_full11", o11)
    data.set("action", action)
    meta = dict(traj.meta, observation_layout="paper10", action_space="discrete")
    return Trajectories(data, traj.episodes.clone(), meta)


def _load(path: pathlib.Path, world: str) -> Trajectories:
    if path.name.endswith(".traj.pt"):
        return cell_view(Trajectories.load(path))
    from cellworld.mouse import load_mouse  # mouse Episode / Experiment JSON files or folders of them

    return load_mouse([path], world=world)


def build_offline_dataset(paths: list[str] | None = None, observation: str = "full11", world: str = "21_05",
                          device="cpu") -> TensorDict:
    """Transitions of the mouse JSON files / folders and ``*.traj.pt`` rollouts in ``paths`` (``None``: the shipped
    mouse episodes), with ``observation`` in the given layout. Raises ``FileNotFoundError`` for a missing path
    and ``ValueError`` for an empty result."""
    from cellworld.mouse import load_mouse, transitions

    if observation not in LAYOUTS:
        raise ValueError(f"observation must be one of {LAYOUTS}, got {observation!r}")
    if paths is None:
        sources = [load_mouse(None, world=world)]
    else:
        paths = [pathlib.Path(p) for p in ([paths] if isinstance(paths, (str, pathlib.Path)) else paths)]
        missing = [str(p) for p in paths if not p.exists()]
        if missing:
            raise FileNotFoundError(f"offline data not found: {missing}")
        sources = [_load(p, world) for p in paths]
    parts, offset = [], 0
    for traj in sources:
        if traj.meta.get("world", world) != world:
            raise ValueError(f"data from world {traj.meta.get('world')!r} cannot be mixed into world {world!r}")
        td = transitions(traj, observation)
        td.set("episode", td.get("episode") + offset)
        offset += traj.num_episodes
        parts.append(td.exclude("observation_full11", "observation_paper10",
                                ("next", "observation_full11"), ("next", "observation_paper10")))
    data = torch.cat(parts, 0) if parts else None
    if data is None or data.shape[0] == 0:
        raise ValueError(f"no transitions in {paths}")
    return data.to(device)
