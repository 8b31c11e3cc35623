"""Every metric on synthetic trajectories whose values are known by construction: a wall-hugger, a waiter, a
straight runner and a random walker (checked against plain-Python reference computations)."""
import itertools
import math

import pytest
import torch

from analysis import metrics as M
from cellworld import geometry as geo
from cellworld.trajectory import from_episodes
from cellworld.world import World

WORLD = World.load("21_05")
GOAL = torch.tensor([1.0, 0.5], dtype=torch.float64)


def episode(xy, visible=None, puffed=None, seed=0, unit=None):
    xy = torch.as_tensor(xy, dtype=torch.float64)
    n = xy.shape[0]
    goal = (xy - GOAL).norm(dim=-1) < 0.1
    vis = torch.zeros(n, dtype=torch.bool) if visible is None else torch.as_tensor(visible, dtype=torch.bool)
    puf = torch.zeros(n, dtype=torch.bool) if puffed is None else torch.as_tensor(puffed, dtype=torch.bool)
    return {"prey_pose": torch.cat([xy, torch.zeros(n, 1, dtype=torch.float64)], -1).float(),
            "predator_pose": torch.zeros(n, 3), "predator_visible": vis, "puffed": puf, "goal_reached": goal,
            "observation": torch.zeros(n, 10), "action": torch.zeros(n, 3), "reward": goal.float() - puf.float(),
            "seed": seed}


def traj(*eps, units=None):
    meta = {"source": "test", "world": "21_05", "dt_s": 0.25, "max_steps": 300,
            "episodes": [{"unit": str(u)} for u in (units or [0] * len(eps))]}
    return from_episodes(list(eps), meta)


def straight_runner():
    """(0.05, 0.5) → +x at 0.15 per step: goal at step 6 (x = 0.95); predator first seen at step 3."""
    xy = [[0.05 + 0.15 * k, 0.5] for k in range(7)]
    vis = [False, False, False, True, True, False, False]
    return episode(xy, visible=vis, puffed=[False, False, False, False, True, False, False])


def wall_hugger():
    """Along the hexagon shrunk by 0.05 (every state 0.05 from the wall): left vertex → lower edges → right
    vertex (which is within 0.1 of the goal), 0.12 per step."""
    r = (geo.ARENA_APOTHEM - 0.05) / math.cos(math.radians(30))
    corners = [torch.tensor([0.5 + r * math.cos(math.radians(a)), 0.5 + r * math.sin(math.radians(a))],
                            dtype=torch.float64) for a in (180, 240, 300, 360)]
    pts = [corners[0]]
    for a, b in itertools.pairwise(corners):
        n = math.ceil(float((b - a).norm()) / 0.12)
        pts += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return episode(torch.stack(pts))


def waiter():
    """8 steps within 0.01 of the start, then straight to the goal at 0.15 per step."""
    xy = [[0.05 + 0.01 * math.cos(k), 0.5 + 0.01 * math.sin(k)] for k in range(9)]
    xy += [[xy[-1][0] + 0.15 * k, 0.5] for k in range(1, 8)]
    return episode(xy)


def random_walker(seed=0, n=80):
    g = torch.Generator().manual_seed(seed)
    p = torch.tensor([0.05, 0.5], dtype=torch.float64)
    out = [p]
    while len(out) < n:
        q = out[-1] + (torch.rand(2, generator=g, dtype=torch.float64) - 0.5) * 0.2
        if float(geo.distance_to_wall(q)) > 0 and float((q - GOAL).norm()) >= 0.1:
            out.append(q)
    xy = torch.stack(out)
    vis = torch.rand(n, generator=g) < 0.3
    puf = vis & (torch.rand(n, generator=g) < 0.2)
    vis[0], puf[0] = False, False
    return episode(xy, visible=vis, puffed=puf)


def test_straight_runner():
    tr = traj(straight_runner())
    assert M.goal_step(tr).tolist() == [6] and M.reached_goal(tr).tolist() == [True]
    assert M.episode_length(tr).tolist() == [6.0]
    assert M.episode_length(tr, between=(5, 50)).tolist() == [6.0]
    assert math.isnan(M.episode_length(tr, between=(7, 50)).item())           # outside the filter
    assert M.puff_count(tr).tolist() == [1.0] and M.success(tr).tolist() == [False]   # puffed: not a success
    # near the wall only at x = 0.05 and x = 0.95 (0.043 from the slanted walls); 0.173 elsewhere
    assert M.wall_fraction(tr).tolist() == pytest.approx([2 / 7])
    assert M.wall_following(tr).tolist() == [False]
    assert M.waiting(tr).tolist() == [False]
    assert M.leave_latency(tr).tolist() == [1.0]
    assert M.slow_steps(tr).tolist() == [0.0]
    det = M.detection_response(tr)
    assert det["t_d"].tolist() == [3]
    assert det["delta_after"].item() == pytest.approx(0.05 - 0.5)  # window clipped to the goal step 6
    assert det["delta_before"].item() == pytest.approx(0.5 - 0.95)
    assert det["retreat"].tolist() == [0.0]
    curve = M.detection_curve(tr, window=4)[0]
    assert curve[4].item() == 0.0 and math.isnan(curve[0].item())  # k = -4 is before t = 0
    assert curve[1].item() == pytest.approx(0.45) and math.isnan(curve[-1].item())  # t = 7 is past the goal
    fs = M.first_steps(tr)[0]
    assert torch.allclose(fs, torch.tensor([[0.2, 0.5], [0.35, 0.5], [0.5, 0.5]], dtype=torch.float64), atol=1e-6)
    counts = M.visit_counts(tr)
    cells = {int(c) for c in geo.nearest_centre(torch.tensor([[0.05 + 0.15 * k, 0.5] for k in range(7)],
                                                             dtype=torch.float64),
                                                WORLD.centres[WORLD.free_ids])}
    assert set(torch.nonzero(counts[0]).squeeze(-1).tolist()) == cells
    assert M.space_explored(counts) == pytest.approx(len(cells) / 295)
    assert float(counts.sum()) == 7


def test_wall_hugger():
    tr = traj(wall_hugger())
    assert torch.allclose(M.wall_distance(tr)[tr.mask], torch.full((int(tr.mask.sum()),), 0.05, dtype=torch.float64))
    assert M.wall_fraction(tr).tolist() == [1.0] and M.wall_following(tr).tolist() == [True]
    assert M.reached_goal(tr).tolist() == [True] and M.success(tr).tolist() == [True]   # no puff
    assert M.waiting(tr).tolist() == [False] and M.leave_latency(tr).tolist() == [1.0]
    assert M.detection_response(tr)["detected"].tolist() == [False]
    assert math.isnan(M.detection_response(tr)["delta_after"].item())


def test_waiter():
    tr = traj(waiter())
    assert M.waiting(tr).tolist() == [True]
    assert M.slow_steps(tr).tolist() == [6.0]
    assert M.leave_latency(tr).tolist() == [9.0]  # step 9 is 0.15 + ~0.01 away
    fs = M.first_steps(tr)[0]
    assert float((fs - torch.tensor([0.05, 0.5], dtype=torch.float64)).norm(dim=-1).max()) <= 0.0101
    # shorter than 6 steps: does not wait even if it never moved
    short = traj(episode([[0.05, 0.5]] * 4))
    assert M.waiting(short).tolist() == [False]


def test_frozen_tail_is_dropped():
    ep = straight_runner()
    tail = {k: (torch.cat([v, v[-1:].expand(10, *v.shape[1:])]) if isinstance(v, torch.Tensor) else v)
            for k, v in ep.items()}
    a, b = traj(ep), traj(tail)
    assert b.length.tolist() == [16]
    assert M.episode_length(b).tolist() == [6.0]
    assert torch.equal(M.visit_counts(a), M.visit_counts(b))
    assert M.wall_fraction(a).tolist() == M.wall_fraction(b).tolist()
    assert M.puff_count(b).tolist() == [1.0]


def test_random_walker_against_reference():
    eps = [random_walker(s, n=40 + 10 * s) for s in range(4)]
    tr = traj(*eps, units=[0, 0, 1, 1])
    counts = M.visit_counts(tr)
    free = WORLD.centres[WORLD.free_ids]
    for e, ep in enumerate(eps):
        xy = ep["prey_pose"][:, :2].double()
        n = xy.shape[0]
        cells = [min(range(295), key=lambda c: float(((p - free[c]) ** 2).sum())) for p in xy]
        assert counts[e].sum() == n
        assert {c for c in cells} == set(torch.nonzero(counts[e]).squeeze(-1).tolist())
        near = [float(geo.distance_to_wall(p)) <= 0.1 for p in xy]
        assert M.wall_fraction(tr)[e].item() == pytest.approx(sum(near) / n)
        first = next((t for t in range(n) if ep["predator_visible"][t]), None)
        d = [float((p - GOAL).norm()) for p in xy]
        det = M.detection_response(tr)
        assert det["t_d"][e].item() == first
        assert det["delta_after"][e].item() == pytest.approx(d[min(first + 4, n - 1)] - d[first])
        assert det["delta_before"][e].item() == pytest.approx(d[first] - d[max(first - 4, 0)])
        assert M.puff_count(tr)[e].item() == int(ep["puffed"].sum())
        assert M.reached_goal(tr)[e].item() is False and M.success(tr)[e].item() is False
        disp = [float((xy[t] - xy[0]).norm()) for t in range(1, 7)]
        assert M.waiting(tr)[e].item() == (max(disp) < 0.1)
        steps = [float((xy[t] - xy[t - 1]).norm()) < 0.1 for t in range(1, 7)]
        assert M.slow_steps(tr)[e].item() == sum(steps)
        occ = [0.0 if bool(geo.point_in_cells(p, WORLD.occluder_centres)) else
               min(float(geo.point_segment_distance(p, v, w)) for hexagon in
                   geo.hexagon_vertices(WORLD.occluder_centres) for v, w in zip(hexagon, hexagon.roll(-1, 0)))
               for p in xy[:8]]
        assert M.occlusion_distance(tr)[e, :8].tolist() == pytest.approx(occ)
    pooled = {c for e in range(4) for c in torch.nonzero(counts[e]).squeeze(-1).tolist()}
    assert M.space_explored(counts) == pytest.approx(len(pooled) / 295)
    assert M.space_explored_per_episode(counts).tolist() == pytest.approx(
        [len(torch.nonzero(counts[e])) / 295 for e in range(4)])
    assert M.space_explored_matched(counts, 4) == M.space_explored(counts)
    assert M.space_explored_per_episode(counts).min() <= M.space_explored_matched(counts, 1) <= \
        M.space_explored_per_episode(counts).max()
    assert M.episode_length(tr, failures=300).tolist() == [300.0] * 4
    assert M.occlusion_fraction(tr).shape == (4,) and M.occlusion_mean_distance(tr).shape == (4,)


def test_overlap_measures():
    a = traj(straight_runner(), wall_hugger())
    b = traj(wall_hugger())
    ca, cb = M.visit_counts(a), M.visit_counts(b)
    p, q = M.occupancy(ca), M.occupancy(cb)
    assert float(p.sum()) == pytest.approx(1.0)
    assert M.histogram_intersection(p, p).item() == pytest.approx(1.0)
    assert M.js_divergence(p, p).item() == pytest.approx(0.0, abs=1e-12)
    # disjoint supports: overlap 0, JS 1 bit
    u = torch.zeros(295, dtype=torch.float64)
    v = u.clone()
    u[:10], v[10:20] = 0.1, 0.1
    assert M.histogram_intersection(u, v).item() == 0.0
    assert M.js_divergence(u, v).item() == pytest.approx(1.0)
    # half-overlapping uniform distributions: overlap 0.5, JS 0.5 bit
    w = torch.zeros(295, dtype=torch.float64)
    w[5:15] = 0.1
    assert M.histogram_intersection(u, w).item() == pytest.approx(0.5)
    assert M.js_divergence(u, w).item() == pytest.approx(0.5)
    # the hugger is half of a's time-weighted occupancy when both have equally many states? check the formula
    expect = float(torch.minimum(p, q).sum())
    assert M.histogram_intersection(p, q).item() == pytest.approx(expect)
    so = M.set_overlap(M.visited(ca).any(0), M.visited(cb).any(0))
    sa, sb = set(torch.nonzero(ca.sum(0)).squeeze(-1).tolist()), set(torch.nonzero(cb.sum(0)).squeeze(-1).tolist())
    assert so["jaccard"].item() == pytest.approx(len(sa & sb) / len(sa | sb))
    assert so["mice_cells"].item() == pytest.approx(len(sa & sb) / len(sb))
    assert so["agent_cells"].item() == pytest.approx(len(sa & sb) / len(sa))
    assert M.matched_set_overlap(cb, cb)["jaccard"] == 1.0


# ---------------------------------------------------------------------------------------------- the yardstick
def still(n=300):
    """A never-moving agent: n states at the start of :func:`route`, no goal."""
    return episode(wall_hugger()["prey_pose"][:1, :2].double().expand(n, 2))


def route(speed, wait=0):
    """``wait`` states at the start, then the wall hugger's route to the goal at ``speed`` arena units per step."""
    pts = wall_hugger()["prey_pose"][:, :2].double()
    dense = torch.cat([torch.stack([a + (b - a) * (i / 50) for i in range(50)]) for a, b in itertools.pairwise(pts)])
    arc = torch.cat([torch.zeros(1, dtype=torch.float64), (dense[1:] - dense[:-1]).norm(dim=-1).cumsum(0)])
    idx = [int(torch.searchsorted(arc, torch.tensor(s, dtype=torch.float64)).clamp(max=len(dense) - 1))
           for s in torch.arange(0.0, float(arc[-1]), speed).tolist()]
    xy = torch.cat([dense[:1].expand(wait, 2), dense[idx], pts[-1:]])
    return episode(xy)


def test_path_cells_of_a_straight_runner_are_every_cell_its_line_crosses():
    tr = traj(straight_runner())
    got = set(torch.nonzero(M.path_cells(tr)[0]).squeeze(-1).tolist())
    dense = torch.stack([torch.linspace(0.05, 0.95, 2001, dtype=torch.float64),
                         torch.full((2001,), 0.5, dtype=torch.float64)], -1)
    expect = set(geo.nearest_centre(dense, WORLD.centres[WORLD.free_ids].double()).tolist())
    assert got == expect
    sampled = set(torch.nonzero(M.visit_counts(tr)[0]).squeeze(-1).tolist())
    assert sampled < got                      # 7 states skip the cells between them; the path does not


def test_path_cells_are_the_brute_force_cells_of_the_analysed_path():
    """Episodes of different lengths (padded) with a frozen tail after the goal: the cells are those of the
    analysed states and of 16 points on each analysed segment, found by the brute-force nearest centre."""
    eps = [straight_runner(), waiter(), random_walker(1), route(0.05, wait=4)]
    tr = traj(*eps)
    got = M.path_cells(tr)
    centres = WORLD.centres[WORLD.free_ids].double()
    xy, m = M.positions(tr), M.analysed_mask(tr)
    frac = torch.arange(16, dtype=torch.float64).view(-1, 1) / 16
    for e in range(len(eps)):
        p = xy[e][m[e]]
        pts = torch.cat([p, (p[:-1].unsqueeze(1) + (p[1:] - p[:-1]).unsqueeze(1) * frac).reshape(-1, 2)])
        expect = torch.zeros(WORLD.num_free, dtype=torch.bool)
        expect[geo.nearest_centre(pts, centres)] = True
        assert torch.equal(got[e], expect)
    assert torch.equal(M.cells(tr), geo.nearest_centre(xy, centres))


def test_occlusion_distance_once_per_distinct_position_is_exact():
    tr = traj(waiter(), straight_runner(), random_walker(2))      # waiting and padding repeat positions
    flat = M.positions(tr).reshape(-1, 1, 1, 2)
    verts = geo.hexagon_vertices(WORLD.occluder_centres.double())
    d = geo.point_segment_distance(flat, verts.unsqueeze(0), verts.roll(-1, 1).unsqueeze(0)).amin((-1, -2))
    d = torch.where(geo.point_in_cells(flat.view(-1, 2), WORLD.occluder_centres.double()), torch.zeros_like(d), d)
    assert torch.equal(M.occlusion_distance(tr), d.view(tr.mask.shape))


def test_path_cells_do_not_depend_on_the_sampling_rate():
    slow, fast = traj(route(0.02)), traj(route(0.12))
    a, b = M.path_cells(slow)[0], M.path_cells(fast)[0]
    assert M.set_overlap(a, b)["jaccard"].item() > 0.9
    sa, sb = M.visited(M.visit_counts(slow))[0], M.visited(M.visit_counts(fast))[0]
    assert M.set_overlap(sa, sb)["jaccard"].item() < 0.6   # the states alone: the fast one skips cells


def test_never_moving_agent_does_not_beat_an_agent_on_the_mice_route():
    """The failure of the time-weighted measure (a mouse reference that waits at the start) and its fix: the
    primary set overlap ranks an agent that takes the mice's route above one that never moves."""
    mice = traj(route(0.03, wait=40), route(0.03, wait=25), units=["m1", "m2"])
    stay, runner = traj(still(), still(200)), traj(route(0.12), route(0.12))
    ref = M.reference(mice, WORLD)
    ms = M.population_metrics(stay, ref, WORLD, matched_n=2)
    mr = M.population_metrics(runner, ref, WORLD, matched_n=2)
    assert ms["occupancy_intersection"] > mr["occupancy_intersection"]    # time-weighted: staying wins
    assert mr["overlap_jaccard"] > 0.8 and ms["overlap_jaccard"] < 0.1      # set overlap: the route wins
    assert ms["overlap_agent_cells"] == 1.0                                 # why |A ∩ M| / |A| is not primary
    assert mr["overlap_mice_cells"] > ms["overlap_mice_cells"]
    # the never-moving agent on the other metrics
    assert ms["success"] == ms["goal_rate"] == 0.0 and math.isnan(ms["episode_length"])
    assert ms["waiting"] == 1.0 and ms["space_explored"] == pytest.approx(1 / 295)
    assert ms["space_explored_pooled"] == pytest.approx(1 / 295)
    # the runner: goal without a puff, length in the 5–50 filter, the route's cells
    assert mr["success"] == 1.0 and 5 <= mr["episode_length"] <= 50 and mr["n_length"] == 2
    assert mr["episode_length"] == mr["episode_length_all"]
    # the mice themselves: 1.0 against their own cells at matched N
    mm = M.population_metrics(mice, ref, WORLD, matched_n=2)
    assert mm["overlap_jaccard"] == 1.0 and math.isnan(mm["episode_length"])   # 62 and 77 steps: outside 5–50


def test_space_explored_per_episode_does_not_grow_with_episodes():
    few, many = traj(*[random_walker(s) for s in range(2)]), traj(*[random_walker(s) for s in range(8)])
    cf, cm = M.path_cells(few), M.path_cells(many)
    per_few, per_many = M.space_explored_per_episode(cf).mean(), M.space_explored_per_episode(cm).mean()
    assert M.space_explored(cm) > M.space_explored(cf)                     # pooled grows with N
    assert M.space_explored_matched(cm, 2) < M.space_explored(cm)          # matched N removes that
    assert abs(float(per_many) - float(per_few)) < 0.5 * float(per_few)   # per episode: the same scale
