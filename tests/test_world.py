"""Worlds: cells, occlusions, navigation tables, visibility, spawn cells and snapping (cellworld.world)."""
import collections
import json
import os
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

#: the original cellworld data the tests compare against, packed by scripts/pack_test_fixtures.py: lab_world.json
#: (world configuration, canonical cell locations, some occlusion and spawn lists, all world names) and 21_05's
#: A* step counts; the lab's next hops and visibility graphs are tests/data/lab_tables/<world>.npz
DATA = pathlib.Path(__file__).resolve().parent / "data"
LAB = json.loads((DATA / "lab_world.json").read_text())

OCCLUDED_21_05 = [3, 18, 24, 34, 36, 48, 58, 68, 78, 82, 93, 116, 121, 123, 131, 141, 157, 163, 164, 171, 176, 204,
                  211, 230, 232, 237, 238, 245, 248, 260, 266, 276, 292, 313, 317, 325]
OTHERS = ["00_00", "10_05", "clump01_05"]
PAIRS = settings(max_examples=150, deadline=None)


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


def test_21_05_matches_original_data():
    w = W21
    original = torch.tensor(LAB["cell_locations"], dtype=torch.float64)
    assert (w.centres - original).abs().max() < 1e-12
    assert w.coords.tolist() == LAB["cell_coordinates"]
    assert [tuple(c) for c in LAB["connection_pattern"]] == list(CONNECTION_PATTERN)
    assert 2 * geo.CELL_RADIUS == pytest.approx(LAB["cell_size"], abs=1e-12)
    assert LAB["occlusions"]["21_05"] == OCCLUDED_21_05
    assert torch.nonzero(w.occluded).flatten().tolist() == OCCLUDED_21_05
    assert w.spawn_ids.tolist() == LAB["spawn_locations"]["21_05"]


def test_21_05_tables_match_original_data():
    w = W21
    with np.load(DATA / "lab_tables" / "21_05.npz") as f:
        hop = torch.from_numpy(f["next_hop"].astype(np.int64))
        vis = torch.from_numpy(np.unpackbits(f["visibility"], axis=1, count=331).astype(bool))
        steps = torch.from_numpy(np.load(DATA / "lab_21_05_steps.npz")["steps"].astype(np.int64))
    assert torch.equal(w.visibility, vis & ~w.occluded.unsqueeze(0) & ~w.occluded.unsqueeze(1))
    assert torch.equal(w.next_hop, hop)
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
    expected = {"clump01_05": "original", "oasis_14_02": "computed_lab_current_rule"}
    assert other.tables_source == expected.get(other.name, "computed_coordinates_rule")
    assert other.num_cells == 331
    assert not bool(other.occluded[other.spawn_ids].any())
    assert len(set(other.spawn_ids.tolist())) == len(other.spawn_ids) > 0
    # visibility is the lab's rule (tests/test_lab_tables.py: equal to the lab's own graphs)
    assert torch.equal(other.visibility, lab_tables.cell_visibility(lab_cell_locations(), other.occluded))


def test_other_worlds_occlusions_match_original(other):
    original = LAB["occlusions"][other.name]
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
    assert shipped == sorted(LAB["spawn_locations"]["clump01_05"])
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
    assert names == LAB["worlds"]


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


# ---------------------------------------------------------------- on-disk cache of computed tables

def _fresh(name):
    """World ``name`` built without the in-process cache (the on-disk cache is whatever MICEBENCH_CACHE_DIR says)."""
    from cellworld.world import _load_world
    return _load_world.__wrapped__(name)


def _assert_same_world(a, b):
    from dataclasses import fields
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, torch.Tensor):
            assert x.dtype == y.dtype and torch.equal(x, y), f.name
        else:
            assert x == y, f.name


def _no_computing(monkeypatch):
    import cellworld.world as cw

    def fail(*args, **kwargs):
        raise AssertionError("computed although the cache holds the tables")
    for mod, fn in ((lab_tables, "next_hop_table"), (lab_tables, "cell_visibility"), (cw, "_lookup_table"),
                    (cw, "_los_candidates")):
        monkeypatch.setattr(mod, fn, fail)


@pytest.fixture
def cache(monkeypatch, tmp_path):
    from cellworld import table_cache
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(tmp_path / "micebench"))
    monkeypatch.setattr(table_cache, "_warned", set())
    return tmp_path / "micebench" / "world_tables"


@pytest.mark.parametrize("name", ["10_05", "clump01_05"])
def test_table_cache_hit_equals_a_fresh_computation(cache, monkeypatch, name):
    from cellworld import table_cache
    cold = _fresh(name)
    entry = cache / table_cache.entry_name(name)
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]  # no temporary file left behind
    assert stat_mode(cache) == 0o700
    with np.load(entry) as f:  # compact: int16 ids, packed visibility; shipped originals are not copied
        expected = ({"snap_free", "los_candidates"} if name == "clump01_05"
                    else {"next_hop", "visibility", "snap_free", "los_candidates"})
        assert set(f.files) == expected
        assert all(f[k].dtype == (np.uint8 if k == "visibility" else np.int16) for k in f.files)
    with monkeypatch.context() as m:
        _no_computing(m)
        cached = _fresh(name)
    _assert_same_world(cached, cold)
    _assert_same_world(cached, World.load(name))  # and equal to the session's world


def stat_mode(path):
    import stat
    return stat.S_IMODE(path.stat().st_mode)


def test_table_cache_name_follows_the_code(monkeypatch):
    from cellworld import table_cache
    name = table_cache.entry_name("10_05")
    assert name.startswith("10_05-") and name.endswith(".npz") and name != table_cache.entry_name("10_06")
    monkeypatch.setattr(table_cache, "FORMAT", table_cache.FORMAT + 1)
    table_cache._code_digest.cache_clear()
    try:
        assert table_cache.entry_name("10_05") != name
    finally:
        monkeypatch.undo()
        table_cache._code_digest.cache_clear()
    assert table_cache.entry_name("10_05") == name


def _corrupt_entries(path, name):
    """Damaged versions of a valid entry: garbage, truncated, a missing key, a wrong dtype, invalid values."""
    good = path.read_bytes()
    with np.load(path) as f:
        tables = {k: f[k] for k in f.files}
    yield b"not an npz file"
    yield good[: len(good) // 2]
    yield b""
    for change in ("drop", "dtype", "hop", "vis", "snap", "los"):
        t = {k: v.copy() for k, v in tables.items()}
        if change == "drop":
            del t["los_candidates"]
        elif change == "dtype":
            t["next_hop"] = t["next_hop"].astype(np.int32)
        elif change == "hop":
            t["next_hop"][0, 330] = 330  # not a neighbour of cell 0
        elif change == "vis":
            t["visibility"][0, 0] ^= 0x40  # breaks the symmetry
        elif change == "snap":
            t["snap_free"][0, 0] = int(np.nonzero(World.load(name).occluded.numpy())[0][0])  # an occluded cell
        else:
            t["los_candidates"][5, 7, 0] = 331
        buf = __import__("io").BytesIO()
        np.savez_compressed(buf, **t)
        yield buf.getvalue()


def test_corrupted_table_cache_entry_is_recomputed(cache):
    from cellworld import table_cache
    name = "10_05"
    reference = _fresh(name)
    entry = cache / table_cache.entry_name(name)
    good = entry.read_bytes()
    for k, bad in enumerate(_corrupt_entries(entry, name)):
        entry.write_bytes(bad)
        _assert_same_world(_fresh(name), reference)
        assert entry.read_bytes() != bad, k  # rewritten with a valid entry
        with np.load(entry) as f, np.load(__import__("io").BytesIO(good)) as g:
            assert all(np.array_equal(f[x], g[x]) for x in g.files)


@pytest.mark.parametrize("problem", ["world_writable", "group_writable", "foreign_owner", "not_a_dir"])
def test_unsafe_table_cache_dir_is_refused(cache, monkeypatch, problem):
    from cellworld import table_cache
    cache.parent.mkdir()
    if problem == "not_a_dir":
        cache.write_text("")
    else:
        cache.mkdir(mode=0o700)
        if problem == "world_writable":
            cache.chmod(0o777)
        elif problem == "group_writable":
            cache.chmod(0o770)
        else:
            uid = os.getuid()
            monkeypatch.setattr(table_cache.os, "getuid", lambda: uid + 1)
    with pytest.warns(RuntimeWarning, match="not using the world-table cache"):
        w = _fresh("00_09")
    _assert_same_world(w, World.load("00_09"))
    if problem != "not_a_dir":
        assert list(cache.iterdir()) == []  # nothing written there
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _fresh("00_00")  # one warning per directory and process


def test_unwritable_table_cache_dir_just_computes(monkeypatch, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(blocker / "micebench"))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        w = _fresh("10_05")
    _assert_same_world(w, World.load("10_05"))
    assert blocker.read_text() == "not a directory"


def test_table_cache_dir_default(monkeypatch, tmp_path):
    from cellworld import table_cache
    monkeypatch.delenv("MICEBENCH_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert table_cache.cache_dir() == tmp_path / "micebench" / "world_tables"
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert table_cache.cache_dir() == tmp_path / "elsewhere" / "world_tables"


def test_failed_table_cache_write_leaves_nothing(cache, monkeypatch):
    from cellworld import table_cache

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(table_cache.np, "savez_compressed", full_disk)
    _assert_same_world(_fresh("00_00"), World.load("00_00"))
    assert list(cache.iterdir()) == []  # the temporary file is removed, no entry appears
