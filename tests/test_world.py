"""Worlds: cells, occlusions, navigation tables, visibility, spawn cells and snapping (cellworld.world)."""
import collections
import json
import pathlib

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cellworld import geometry as geo
from cellworld import lab_tables
from cellworld.world import CONNECTION_PATTERN, World, grid_coordinates, lab_cell_locations, list_worlds

torch.set_num_threads(1)

SHARED = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "cellworld"
needs_shared = pytest.mark.skipif(not SHARED.is_dir(), reason="original cellworld data not available")

OCCLUDED_21_05 = [3, 18, 24, 34, 36, 48, 58, 68, 78, 82, 93, 116, 121, 123, 131, 141, 157, 163, 164, 171, 176, 204,
                  211, 230, 232, 237, 238, 245, 248, 260, 266, 276, 292, 313, 317, 325]
OTHERS = ["00_00", "10_05", "clump01_05"]
PAIRS = settings(max_examples=150, deadline=None)


def _shared_json(*parts):
    return json.loads(SHARED.joinpath(*parts).read_text())


class _Lazy:
    """A world loaded on first use (not a fixture, so that hypothesis reports stay short)."""

    def __init__(self, name):
        self.name = name

    def __getattr__(self, attr):
        return getattr(World.load(self.name), attr)

    def __repr__(self):
        return f"World({self.name!r})"


W21 = _Lazy("21_05")


@pytest.fixture(scope="module", params=["21_05"] + OTHERS)
def world(request):
    return World.load(request.param)


@pytest.fixture(scope="module", params=OTHERS)
def other(request):
    return World.load(request.param)


# ---------------------------------------------------------------- graph helpers (independent of world.py)

def _neighbours(coords):
    index = {tuple(c): i for i, c in enumerate(coords.tolist())}
    return [[index[(cx + dx, cy + dy)] for dx, dy in CONNECTION_PATTERN if (cx + dx, cy + dy) in index]
            for cx, cy in coords.tolist()]


def _bfs_distances(w):
    """All-pairs hop distances [331, 331] on the 6-neighbour free-cell graph (-1: unreachable or occluded)."""
    nb = _neighbours(w.coords)
    free = (~w.occluded).tolist()
    n = len(nb)
    dist = np.full((n, n), -1, dtype=np.int64)
    for s in range(n):
        if not free[s]:
            continue
        dist[s, s] = 0
        queue = collections.deque([s])
        while queue:
            u = queue.popleft()
            for v in nb[u]:
                if free[v] and dist[s, v] < 0:
                    dist[s, v] = dist[s, u] + 1
                    queue.append(v)
    return torch.from_numpy(dist)


_DIST = {}


def bfs(w):
    if w.name not in _DIST:
        _DIST[w.name] = _bfs_distances(w)
    return _DIST[w.name]


def _path(w, src, dst):
    """The next-hop chain src, …, dst."""
    cells = [src]
    while cells[-1] != dst:
        nxt = int(w.next_hop[cells[-1], dst])
        assert nxt != cells[-1], "next-hop chain stalled"
        cells.append(nxt)
        assert len(cells) <= 331
    return cells


def _reference_waypoints(w, src, dst):
    """The original navigation's waypoint rule on the next-hop chain."""
    chain = _path(w, src, dst)
    ref, out = src, []
    for prev, cell in zip(chain, chain[1:]):
        if not bool(w.visibility[ref, cell]):
            out.append(prev)
            ref = prev
    return out + [dst]


def _waypoints(w, src, dst):
    n = int(w.waypoint_count[src, dst])
    row = w.waypoints[src, dst].tolist()
    assert all(c == -1 for c in row[n:])
    return row[:n]


# ---------------------------------------------------------------- 21_05

def test_21_05_cells():
    w = W21
    assert w.num_cells == 331 and w.coords.shape == (331, 2) and w.centres.shape == (331, 2)
    assert w.centres.dtype == torch.float64
    assert torch.nonzero(w.occluded).flatten().tolist() == OCCLUDED_21_05
    assert w.num_free == 295
    assert w.free_ids.tolist() == [i for i in range(331) if i not in OCCLUDED_21_05]
    assert bool((w.free_ids[1:] > w.free_ids[:-1]).all())
    assert torch.equal(w.action_of_cell[w.free_ids], torch.arange(295))
    assert bool((w.action_of_cell[w.occluded] == -1).all())
    assert torch.equal(w.occluder_centres, w.centres[w.occluded])
    assert w.tables_source == "original"


def test_21_05_spawn_cells():
    w = W21
    assert len(w.spawn_ids) == 39
    assert len(set(w.spawn_ids.tolist())) == 39
    assert not bool(w.occluded[w.spawn_ids].any())


def test_grid_coordinates():
    c = grid_coordinates()
    assert c.shape == (331, 2)
    assert c.tolist() == sorted(c.tolist())
    assert bool(((c.sum(1) % 2) == 0).all()) and bool((c[:, 1].abs() <= 10).all())
    assert bool((c.abs().sum(1) <= 20).all())
    # the centres lie in the arena, the outermost ring on its wall's inner side
    centres = geo.cell_centres(c)
    assert bool(geo.point_in_arena(centres, margin=geo.CELL_APOTHEM - 1e-12).all())
    assert torch.allclose(centres[0], torch.tensor([1 / 32, 0.5], dtype=torch.float64), atol=1e-15)


@needs_shared
def test_21_05_matches_original_data():
    w = W21
    locations = _shared_json("world_implementation", "hexagonal.canonical")["cell_locations"]
    original = torch.tensor([[c["x"], c["y"]] for c in locations], dtype=torch.float64)
    assert (w.centres - original).abs().max() < 1e-12
    config = _shared_json("world_configuration", "hexagonal")
    assert w.coords.tolist() == [[c["x"], c["y"]] for c in config["cell_coordinates"]]
    assert [(c["x"], c["y"]) for c in config["connection_pattern"]] == list(CONNECTION_PATTERN)
    size = _shared_json("world_implementation", "hexagonal.canonical")["cell_transformation"]["size"]
    assert 2 * geo.CELL_RADIUS == pytest.approx(size, abs=1e-12)
    assert _shared_json("cell_group", "hexagonal.21_05.occlusions") == OCCLUDED_21_05
    assert w.spawn_ids.tolist() == _shared_json("cell_group", "hexagonal.21_05.spawn_locations")


@needs_shared
def test_21_05_tables_match_original_data():
    w = W21
    vis = _shared_json("graph", "hexagonal.21_05.cell_visibility")
    original = torch.zeros(331, 331, dtype=torch.bool)
    for a, row in enumerate(vis):
        original[a, row] = True
    original &= ~w.occluded.unsqueeze(0) & ~w.occluded.unsqueeze(1)
    assert torch.equal(w.visibility, original)
    astar = _shared_json("paths", "hexagonal.21_05.astar")
    index = {tuple(c): i for i, c in enumerate(w.coords.tolist())}
    moves = torch.tensor([[m["x"], m["y"]] for m in astar["moves"]]).view(331, 331, 2)
    target = w.coords.unsqueeze(1) + moves
    hop = torch.tensor([[index[tuple(c)] for c in row] for row in target.tolist()])
    assert torch.equal(w.next_hop, hop)
    steps = torch.tensor(astar["steps"]).view(331, 331)
    free = ~w.occluded
    pair = free.unsqueeze(0) & free.unsqueeze(1)
    assert torch.equal(steps[pair], bfs(w)[pair])


def test_21_05_next_hop_0_to_330():
    assert len(_path(W21, 0, 330)) - 1 == 21
    assert int(bfs(W21)[0, 330]) == 21


# ---------------------------------------------------------------- every world

def test_next_hop_is_a_neighbour_one_hop_closer(world):
    dist = bfs(world)
    n = 331
    src = torch.arange(n).unsqueeze(1).expand(n, n)
    dst = torch.arange(n).unsqueeze(0).expand(n, n)
    hop = world.next_hop
    reach = (dist > 0)  # free pairs src != dst that are connected
    neighbour = torch.zeros(n, n, dtype=torch.bool)
    for i, nb in enumerate(_neighbours(world.coords)):
        neighbour[i, nb] = True
    assert bool(neighbour[src[reach], hop[reach]].all())
    assert torch.equal(dist[hop[reach], dst[reach]], dist[reach] - 1)
    assert not bool(world.occluded[hop[reach]].any())
    diag = torch.arange(n)
    assert torch.equal(hop[diag, diag], diag)
    free = ~world.occluded
    assert bool((dist[free][:, free] >= 0).all()), "the free cells of shipped worlds are connected"


def test_visibility_properties(world):
    v = world.visibility
    free = ~world.occluded
    assert torch.equal(v, v.T)
    assert not bool(v[world.occluded].any()) and not bool(v[:, world.occluded].any())
    assert bool(v[free][:, free].diagonal().all())
    # neighbouring free cells see each other
    for i, nb in enumerate(_neighbours(world.coords)):
        if free[i]:
            assert all(bool(v[i, j]) for j in nb if free[j])


def test_waypoints_all_pairs(world):
    n = 331
    wp, count = world.waypoints, world.waypoint_count
    free = ~world.occluded
    pair = free.unsqueeze(0) & free.unsqueeze(1)
    dst = torch.arange(n).unsqueeze(0).expand(n, n)
    last = wp.gather(-1, (count - 1).clamp_min(0).unsqueeze(-1)).squeeze(-1)
    assert torch.equal(last[pair], dst[pair])
    dist = bfs(world)
    diag = torch.arange(n)
    assert bool((count[diag[free], diag[free]] == 1).all())
    off = pair & (dist > 0)
    assert bool((count[off] <= dist[off]).all()) and bool((count[off] >= 1).all())
    # consecutive waypoints (starting at src) are mutually visible; padding is -1
    src = torch.arange(n).unsqueeze(1).expand(n, n)
    prev = src
    for k in range(wp.shape[-1]):
        used = pair & (k < count)
        cur = wp[..., k]
        assert bool(world.visibility[prev[used], cur[used]].all())
        assert bool(world.visibility[cur[used], prev[used]].all())
        assert bool((cur[pair & (k >= count)] == -1).all())
        prev = torch.where(used, cur, prev)


@PAIRS
@given(st.integers(0, 294), st.integers(0, 294))
def test_waypoints_random_pairs_21_05(a, b):
    w = W21
    src, dst = int(w.free_ids[a]), int(w.free_ids[b])
    got = _waypoints(w, src, dst)
    assert got == _reference_waypoints(w, src, dst)
    assert got[-1] == dst
    chain = [src] + got
    for u, v in zip(chain, chain[1:]):
        assert bool(w.visibility[u, v]) and bool(w.visibility[v, u])
    if src == dst:
        assert got == [dst]
    else:
        assert len(got) <= int(bfs(w)[src, dst])


def test_waypoints_random_pairs_other_worlds(other):
    g = torch.Generator().manual_seed(4)
    pairs = other.free_ids[torch.randint(other.num_free, (200, 2), generator=g)]
    for src, dst in pairs.tolist():
        assert _waypoints(other, src, dst) == _reference_waypoints(other, src, dst)


# ---------------------------------------------------------------- other worlds

def test_other_worlds_tables_source(other):
    assert other.tables_source == ("original" if other.name == "clump01_05" else "lab_rule")
    assert other.num_cells == 331
    assert not bool(other.occluded[other.spawn_ids].any())
    assert len(set(other.spawn_ids.tolist())) == len(other.spawn_ids) > 0
    # visibility is the lab's rule (tests/test_lab_tables.py: equal to the lab's own graphs)
    assert torch.equal(other.visibility, lab_tables.cell_visibility(lab_cell_locations(), other.occluded))


@needs_shared
def test_other_worlds_occlusions_match_original(other):
    original = _shared_json("cell_group", f"hexagonal.{other.name}.occlusions")
    assert torch.nonzero(other.occluded).flatten().tolist() == sorted(original)


def test_00_00_open_world():
    w = World.load("00_00")
    assert w.num_free == 331 and w.occluder_centres.shape == (0, 2)
    assert bool(w.visibility.all())
    assert bool((w.waypoint_count == 1).all())
    # next-hop paths are straight shortest paths: hop count = hexagonal distance in doubled coordinates
    d = w.coords.unsqueeze(0) - w.coords.unsqueeze(1)
    hexdist = torch.maximum(d[..., 1].abs(), (d[..., 0].abs() + d[..., 1].abs()) // 2)
    assert torch.equal(bfs(w), hexdist)
    g = torch.Generator().manual_seed(5)
    for src, dst in torch.randint(331, (100, 2), generator=g).tolist():
        assert len(_path(w, src, dst)) - 1 == int(hexdist[src, dst])
        assert _waypoints(w, src, dst) == [dst]  # the robot heads straight for the destination


def test_default_spawn_rule_10_05():
    w = World.load("10_05")
    start = int(w.snap(torch.tensor([0.05, 0.5], dtype=torch.float64)))
    assert start == int(w.snap_free[50, 500])
    assert not bool(w.visibility[start, w.spawn_ids].any())
    assert bool((w.centres[w.spawn_ids, 0] >= 0.4).all())
    expected = [int(c) for c in w.free_ids if w.centres[c, 0] >= 0.4 and not w.visibility[start, c]]
    assert w.spawn_ids.tolist() == expected


def test_clump01_05_uses_shipped_spawn_locations():
    w = World.load("clump01_05")
    shipped = json.loads((pathlib.Path(__file__).resolve().parents[1] / "cellworld" / "data" / "worlds.json")
                         .read_text())["spawn_locations"]["clump01_05"]
    assert w.spawn_ids.tolist() == shipped
    if SHARED.is_dir():
        assert shipped == _shared_json("cell_group", "hexagonal.clump01_05.spawn_locations")
    # the shipped list is not what the default rule would give (free cells with x ≥ 0.4 hidden from the start)
    start = int(w.snap_free[50, 500])
    rule = [int(c) for c in w.free_ids if w.centres[c, 0] >= 0.4 and not w.visibility[start, c]]
    assert w.spawn_ids.tolist() != rule


# ---------------------------------------------------------------- names, errors, caching

def test_list_worlds():
    names = list_worlds()
    assert len(names) == 790 == len(set(names))
    assert "21_05" in names and "00_00" in names and "clump01_05" in names
    assert names == sorted(names)
    if SHARED.is_dir():
        shipped = {p.name[len("hexagonal."):-len(".occlusions")] for p in (SHARED / "cell_group").glob("*.occlusions")}
        assert set(names) == shipped


@pytest.mark.parametrize("name", ["nope", "21_99", "", "hexagonal.21_05"])
def test_unknown_world_raises(name):
    with pytest.raises(ValueError, match="list_worlds"):
        World.load(name)


def test_load_is_cached_and_to_device():
    a = World.load("21_05")
    assert World.load("21_05") is a
    assert a.to("cpu") is a
    assert a.device == torch.device("cpu")


# ---------------------------------------------------------------- lookup snapping

@pytest.mark.parametrize("name", ["21_05", "clump01_05"])
def test_snap_lookup_matches_brute_force_float32(name):
    w = World.load(name)
    rng = np.random.default_rng(6)
    ij = rng.integers(0, 1000, (4000, 2))
    ij = np.concatenate([ij, [[0, 0], [999, 999], [0, 999], [500, 500], [50, 500]]])
    g = (np.arange(1000, dtype=np.float32) + np.float32(0.5)) / np.float32(1000)
    x, y = g[ij[:, 0]], g[ij[:, 1]]
    for ids, table in ((w.free_ids, w.snap_free), (torch.arange(331), w.snap_any)):
        c = w.centres[ids].numpy().astype(np.float32)
        d2 = (c[None, :, 0] - x[:, None]) ** 2 + (c[None, :, 1] - y[:, None]) ** 2
        expected = ids.numpy()[d2.argmin(1)]  # argmin: ties to the lowest id
        assert np.array_equal(table[ij[:, 0], ij[:, 1]].numpy(), expected)
    # World.snap / cell_of on the grid points read the same entries
    xy = torch.from_numpy((ij + 0.5) / 1000)
    assert torch.equal(w.snap(xy), w.snap_free[ij[:, 0], ij[:, 1]])
    assert torch.equal(w.cell_of(xy), w.snap_any[ij[:, 0], ij[:, 1]])
    assert not bool(w.occluded[w.snap_free].any())


def test_shipped_lookup_tables_equal_a_fresh_computation():
    from cellworld.world import _lookup_table
    w = World.load("21_05")
    assert torch.equal(w.snap_any, _lookup_table(w.centres, torch.arange(w.num_cells)))
    assert torch.equal(w.snap_free, _lookup_table(w.centres, w.free_ids))


@pytest.mark.parametrize("name", ["10_05", "00_09"])
def test_lookup_shortcut_equals_the_full_search(name):
    """Computed snap_free (searching only where the nearest cell is occluded) equals the brute force."""
    from cellworld.world import _lookup_table
    w = World.load(name)
    assert torch.equal(w.snap_free, _lookup_table(w.centres, w.free_ids))
