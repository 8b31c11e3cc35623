"""Where the predator spawns (analysis.spawn) and the episode-length readings that the study report adds
(analysis.metrics): the on-line spawn cells of the faithful arena, each episode's spawn cell read from its
trajectory, the stored arena distribution, lengths of successful episodes and lengths without waiting, and the
reference's overlap with itself."""
import json
import math
import pathlib

import torch

from analysis import metrics as M
from analysis import spawn as SP
from cellworld.constants import GOAL_XY, START_POSE
from cellworld.trajectory import from_episodes
from cellworld.world import World

WORLD = World.load("21_05")
ROOT = pathlib.Path(__file__).resolve().parents[1]


def _episode(xy, predator, puffed=None):
    xy = torch.as_tensor(xy, dtype=torch.float64)
    n = xy.shape[0]
    goal = (xy - torch.tensor(GOAL_XY, dtype=torch.float64)).norm(dim=-1) < 0.1
    puf = torch.zeros(n, dtype=torch.bool) if puffed is None else torch.as_tensor(puffed, dtype=torch.bool)
    pred = torch.tensor([*predator, 0.0]).expand(n, 3).clone()
    return {"prey_pose": torch.cat([xy, torch.zeros(n, 1, dtype=torch.float64)], -1).float(),
            "predator_pose": pred, "predator_visible": torch.zeros(n, dtype=torch.bool), "puffed": puf,
            "goal_reached": goal, "observation": torch.zeros(n, 10), "action": torch.zeros(n, 3),
            "reward": goal.float() - puf.float(), "seed": 0}


def _traj(*eps):
    meta = {"source": "test", "world": "21_05", "dt_s": 0.25, "max_steps": 300,
            "episodes": [{"unit": "0"} for _ in eps]}
    return from_episodes(list(eps), meta)


def test_on_line_cells_of_the_faithful_arena():
    line = SP.on_line_cells(WORLD)
    assert WORLD.spawn_ids.numel() == 39 and len(line) == 14          # 14 of the 39 spawn cells
    d = SP.line_distance(WORLD.centres[torch.as_tensor(line)])
    assert bool((d <= SP.CAPTURE_RADIUS).all())
    off = [int(i) for i in WORLD.spawn_ids if int(i) not in line]
    assert bool((SP.line_distance(WORLD.centres[torch.as_tensor(off)]) > SP.CAPTURE_RADIUS).all())
    # the segment's ends and its middle are at distance 0; a point 0.3 off the middle at 0.3
    a, g = torch.tensor(START_POSE[:2], dtype=torch.float64), torch.tensor(GOAL_XY, dtype=torch.float64)
    mid = (a + g) / 2
    normal = torch.tensor([-(g - a)[1], (g - a)[0]]) / (g - a).norm()
    assert SP.line_distance(torch.stack([a, g, mid])).abs().max() < 1e-12
    assert abs(float(SP.line_distance(mid + 0.3 * normal)) - 0.3) < 1e-12


def test_spawn_cells_are_read_from_the_predator_at_t0():
    line, off = SP.on_line_cells(WORLD)[0], next(int(i) for i in WORLD.spawn_ids if int(i) not in
                                                  SP.on_line_cells(WORLD))
    run = [[0.05 + 0.15 * k, 0.5] for k in range(7)]
    eps = [_episode(run, WORLD.centres[c].tolist()) for c in (line, off)]
    assert SP.spawn_cells(_traj(*eps), WORLD).tolist() == [line, off]


def test_the_stored_arena_distribution_is_a_distribution_of_its_spawn_cells():
    arena = json.loads((ROOT / "results" / "paper_regime" / SP.ARENA_FILE).read_text())
    counts = {int(k): v for k, v in arena["counts"].items()}
    assert sum(counts.values()) == arena["episodes"] == 1000
    assert set(counts) <= {int(i) for i in WORLD.spawn_ids} and arena["on_line_cells"] == SP.on_line_cells(WORLD)
    share = sum(v for k, v in counts.items() if k in arena["on_line_cells"]) / arena["episodes"]
    assert math.isclose(share, arena["on_line_share"]) and 0.3 < share < 0.45    # 14 of 39 cells: ~0.36 if uniform


def test_successful_length_and_length_without_waiting():
    run = [[0.05 + 0.15 * k, 0.5] for k in range(7)]                           # goal at step 6
    wait = [[0.05, 0.5]] * 4 + run                                               # 4 still steps first: goal at 10
    puffed = _episode(run, [0.5, 0.9], puffed=[False, False, True, False, False, False, False])
    tr = _traj(_episode(run, [0.5, 0.9]), _episode(wait, [0.5, 0.9]), puffed)
    assert M.episode_length(tr).tolist() == [6.0, 10.0, 6.0]                   # goal-reaching, puffed or not
    ok = M.episode_length(tr, between=M.LENGTH_FILTER, successful=True)
    assert ok[:2].tolist() == [6.0, 10.0] and math.isnan(ok[2])                # the puffed one is not a success
    assert M.moving_steps_to_goal(tr).tolist() == [6.0, 6.0, 6.0]              # the waiting steps left out


def test_self_overlap_is_the_mouse_vs_mouse_ceiling():
    same = torch.zeros(4, WORLD.free_ids.numel())
    same[:, :5] = 1.0                                                            # 4 episodes on the same 5 cells
    assert M.self_overlap(same, 2) == 1.0
    split = torch.zeros(2, WORLD.free_ids.numel())
    split[0, :4], split[1, 2:6] = 1.0, 1.0                                       # 2 shared of 6: Jaccard 1/3
    assert math.isclose(M.self_overlap(split, 1), 1 / 3)
    assert math.isnan(M.self_overlap(split[:1], 1))                              # one episode: no ceiling
