"""Where the predator spawns, and success read on the arena's own spawn distribution (docs/ANALYSIS.md
§Statistics, "Spawns and post-stratification").

A straight run to the goal is puffed mostly when the predator spawns near the start–goal line, so an evaluation
set's share of such spawns moves every success figure. Each episode's spawn cell is read from its trajectory (the
predator's position at t = 0, :func:`spawn_cells`); a spawn is **on the line** when its cell centre lies within the
capture radius (0.1) of the segment from the prey's start to the goal (:func:`on_line_cells`). The arena's own
distribution is measured once over fresh seeded resets (:func:`arena_spawns`) and stored with the study
(``results/<study>/arena_spawns.json``); :func:`post_stratified` reweights a set's success to it.
"""
from __future__ import annotations

import json
import math
import pathlib

import numpy as np
import torch

from cellworld.config import BotEvadeConfig
from cellworld.constants import GOAL_XY, START_POSE
from cellworld.geometry import nearest_centre
from cellworld.trajectory import Trajectories
from cellworld.world import World

#: the capture (puff) radius of the arena (the env's default), arena units: a spawn this close to the start–goal
#: line is "on the line"
CAPTURE_RADIUS = BotEvadeConfig.capture_radius
#: fresh episodes of the arena's spawn distribution
ARENA_EPISODES = 1000
ARENA_FILE = "arena_spawns.json"


def line_distance(xy: torch.Tensor) -> torch.Tensor:
    """[...] distance (arena units) of points [..., 2] to the segment from the prey's start to the goal."""
    a = torch.tensor(START_POSE[:2], dtype=torch.float64)
    d = torch.tensor(GOAL_XY, dtype=torch.float64) - a
    p = xy.to(torch.float64)
    t = (((p - a) @ d) / (d @ d)).clamp(0.0, 1.0)
    return (p - (a + t.unsqueeze(-1) * d)).norm(dim=-1)


def on_line_cells(world: World, radius: float = CAPTURE_RADIUS) -> list[int]:
    """The spawn cells (world cell ids) whose centre lies within ``radius`` of the start–goal segment."""
    ids = world.spawn_ids
    return [int(i) for i in ids[line_distance(world.centres[ids]) <= radius]]


def spawn_cells(traj: Trajectories, world: World) -> torch.Tensor:
    """[E] long: each episode's predator spawn cell (world cell id nearest to the predator at t = 0)."""
    ids = world.spawn_ids
    return ids[nearest_centre(traj["predator_pose"][:, 0, :2].to(torch.float64), world.centres[ids].to(torch.float64))]


def arena_spawns(env_cfg: dict, world: World, episodes: int = ARENA_EPISODES, seed: int = 0) -> dict:
    """The arena's spawn distribution over ``episodes`` fresh episodes: one reset of as many envs after
    ``set_seed(seed)`` (``env_cfg``: the runs' env options). {"episodes", "seed", "capture_radius",
    "on_line_cells", "on_line_share", "counts" (cell id → episodes)}."""
    from cellworld import BotEvadeEnv

    options = {k: v for k, v in env_cfg.items() if k != "_target_"}
    env = BotEvadeEnv(**{**options, "num_envs": int(episodes), "device": "cpu"})
    env.set_seed(int(seed))
    xy = env.reset().get("predator_pose")[..., :2].reshape(-1, 2)
    ids = world.spawn_ids
    cells = ids[nearest_centre(xy.to(torch.float64), world.centres[ids].to(torch.float64))]
    line = on_line_cells(world)
    values, counts = torch.unique(cells, return_counts=True)
    return {"episodes": int(episodes), "seed": int(seed), "capture_radius": CAPTURE_RADIUS,
            "spawn_cells": int(ids.numel()), "on_line_cells": line,
            "on_line_share": float(np.isin(cells.numpy(), line).mean()),
            "counts": {str(int(v)): int(c) for v, c in zip(values, counts)}}


def load_or_measure(path: pathlib.Path, env_cfg: dict, world: World) -> dict:
    """The study's stored arena distribution (``path``), measured and written there if absent."""
    path = pathlib.Path(path)
    if path.exists():
        return json.loads(path.read_text())
    out = arena_spawns(env_cfg, world)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    return out


def post_stratified(success, on_line, share_on_line: float) -> float:
    """Success reweighted to the arena's spawns: share_on_line · (success on on-line spawns) + (1 − share) ·
    (success on the others); ``success``, ``on_line``: [E] per episode. NaN when a stratum with weight is empty."""
    s, on = np.asarray(success, dtype=np.float64), np.asarray(on_line, dtype=bool)
    parts = [(share_on_line, s[on]), (1.0 - share_on_line, s[~on])]
    if any(w > 0 and v.size == 0 for w, v in parts):
        return math.nan
    return float(sum(w * v.mean() for w, v in parts if w > 0))
