"""The import of the lab's published tables (cellworld/import_tables.py) from a local copy of the lab's data
repository: a miniature copy is written from the shipped fixtures (tests/data/lab_tables/<world>.npz) in the lab's
layout and JSON formats (for 00_09, 10_05 and 21_05 the files written were checked once to equal, as JSON, the
lab's own files), imported into a private cache, and loaded back; malformed files give clear errors."""
import hashlib
import json
import pathlib
import shutil
from unittest import mock

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from cellworld import World, import_tables, table_cache
from cellworld.import_tables import PublishedTablesError, check_tables, import_world, main
from cellworld.world import (CONNECTION_PATTERN, _load_world, _world_index, grid_coordinates, occlusion_mask,
                             tables_source)

FIXTURES = pathlib.Path(__file__).resolve().parent / "data" / "lab_tables"
N = 331


def _fixture(world):
    with np.load(FIXTURES / f"{world}.npz") as f:
        hop = torch.from_numpy(f["next_hop"].astype(np.int64))
        vis = torch.from_numpy(np.unpackbits(f["visibility"], axis=1, count=N).astype(bool))
    return hop, vis


def _steps(hop):
    """The lab's ``steps``: hops along the moves from src until dst, -1 where they never get there."""
    dst = torch.arange(N).unsqueeze(0).expand(N, N)
    cur = torch.arange(N).unsqueeze(1).expand(N, N).clone()
    steps = torch.zeros(N, N, dtype=torch.long)
    for _ in range(N):
        moving = cur != dst
        if not moving.any():
            break
        nxt = hop[cur, dst]
        steps += moving.long()
        cur = torch.where(moving, nxt, cur)
    return torch.where(cur == dst, steps, -1)


def write_lab_copy(root, world):
    """Write world ``world``'s fixture tables under ``root`` in the lab's layout and formats:
    paths/hexagonal.<world>.astar, graph/hexagonal.<world>.cell_visibility, cell_group/hexagonal.<world>.occlusions."""
    hop, vis = _fixture(world)
    steps = _steps(hop)
    coords = grid_coordinates()
    moves = (coords[hop] - coords.unsqueeze(1)).reshape(-1, 2).tolist()
    for folder in ("paths", "graph", "cell_group"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    (root / "paths" / f"hexagonal.{world}.astar").write_text(json.dumps(
        {"moves": [{"x": x, "y": y} for x, y in moves], "steps": steps.reshape(-1).tolist()}, separators=(",", ":")))
    (root / "graph" / f"hexagonal.{world}.cell_visibility").write_text(
        json.dumps([row.nonzero().flatten().tolist() for row in vis]))
    (root / "cell_group" / f"hexagonal.{world}.occlusions").write_text(json.dumps(_world_index()["occlusions"][world]))
    return root


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """A private, empty world-table cache; the in-process World cache is cleared before and after."""
    monkeypatch.setenv("MICEBENCH_CACHE_DIR", str(tmp_path / "micebench"))
    monkeypatch.setattr(table_cache, "_warned", set())
    _load_world.cache_clear()
    yield tmp_path / "micebench" / "world_tables"
    _load_world.cache_clear()


@pytest.fixture(scope="module")
def lab_copy(tmp_path_factory):
    """A miniature copy of the lab's data repository with the published tables of 10_05 and 21_05."""
    root = tmp_path_factory.mktemp("cellworld_data")
    for world in ("10_05", "21_05"):
        write_lab_copy(root, world)
    return root


def test_import_round_trip(cache, lab_copy, capsys):
    before = World.load("10_05")  # computed first: its entry then serves the other tables after the import
    assert before.tables_source == "computed_coordinates_rule"
    assert main([str(lab_copy)]) == 0
    out = capsys.readouterr().out
    assert "10_05: checked and imported into" in out and "coordinates_rule 100 %" in out
    assert "21_05: checked; equal to the published tables shipped with micebench" in out

    w = World.load("10_05")
    hop, vis = _fixture("10_05")
    assert w.tables_source == tables_source("10_05") == "imported"
    assert torch.equal(w.next_hop, hop) and torch.equal(w.visibility, vis)
    assert torch.equal(w.waypoints, before.waypoints)  # the same tables as coordinates_rule, so the same paths
    p = w.tables_provenance
    astar = lab_copy / "paths" / "hexagonal.10_05.astar"
    assert p["astar"] == str(astar.resolve()) and p["astar_sha256"] == hashlib.sha256(astar.read_bytes()).hexdigest()
    assert p["cell_visibility_sha256"] == hashlib.sha256(
        (lab_copy / "graph" / "hexagonal.10_05.cell_visibility").read_bytes()).hexdigest()
    assert p["computed_rules_agree_pct"] == {"lab_current_rule": 79.3, "coordinates_rule": 100.0,
                                             "visibility_rule": 100.0}
    entry = cache / table_cache.published_entry_name("10_05")
    assert p["file"] == str(entry) and entry.stat().st_size < 60_000  # packed: the JSON is ~2 MB
    assert World.load("21_05").tables_source == "original"  # shipped published tables are kept
    assert not (cache / table_cache.published_entry_name("21_05")).exists()


def test_imported_tables_win_over_a_computed_entry_and_survive_code_changes(cache, lab_copy, monkeypatch):
    import_world(lab_copy, "10_05")
    monkeypatch.setattr(table_cache, "FORMAT", table_cache.FORMAT + 1)  # any code change: new computed entries
    table_cache._code_digest.cache_clear()
    try:
        _load_world.cache_clear()
        assert World.load("10_05").tables_source == "imported"
    finally:
        monkeypatch.undo()
        table_cache._code_digest.cache_clear()


def test_damaged_imported_entry_falls_back_to_computed_tables(cache, lab_copy):
    import_world(lab_copy, "10_05")
    entry = cache / table_cache.published_entry_name("10_05")
    entry.write_bytes(entry.read_bytes()[:100])
    _load_world.cache_clear()
    with pytest.warns(RuntimeWarning, match="ignoring the imported tables"):
        w = World.load("10_05")
    assert w.tables_source == "computed_coordinates_rule"


def test_import_refuses_an_unsafe_cache(cache, lab_copy):
    cache.mkdir(parents=True, mode=0o700)
    cache.chmod(0o777)
    with pytest.warns(RuntimeWarning, match="not using the world-table cache"):
        with pytest.raises(PublishedTablesError, match="cannot be written"):
            import_world(lab_copy, "10_05")


def test_import_of_a_shipped_world_that_differs(cache, tmp_path):
    root = write_lab_copy(tmp_path / "copy", "21_05")
    vis = root / "graph" / "hexagonal.21_05.cell_visibility"
    rows = json.loads(vis.read_text())
    a, b = next((a, b) for a in range(N) for b in rows[a] if a != b)
    rows[a].remove(b)
    rows[b].remove(a)  # still consistent, but not the shipped graph
    vis.write_text(json.dumps(rows))
    with pytest.raises(PublishedTablesError, match="differ from the published tables shipped"):
        import_world(root, "21_05")


# ---------------------------------------------------------------- malformed files

def _pair_off_shortest_path(world):
    """(src, dst, neighbour): a free neighbour of src that is not one hop closer to dst."""
    hop, _ = _fixture(world)
    steps = _steps(hop)
    coords = grid_coordinates()
    where = {tuple(c): i for i, c in enumerate(coords.tolist())}
    occluded = set(_world_index()["occlusions"][world])
    for s in range(N):
        for d in range(N):
            if steps[s, d] < 2:
                continue
            for dx, dy in CONNECTION_PATTERN:
                nb = where.get((coords[s, 0].item() + dx, coords[s, 1].item() + dy))
                if nb is not None and nb not in occluded and steps[nb, d] >= steps[s, d]:
                    return s, d, nb
    raise AssertionError("no such pair")


def _mutate(root, kind):
    astar = root / "paths" / "hexagonal.10_05.astar"
    vis = root / "graph" / "hexagonal.10_05.cell_visibility"
    a, v = json.loads(astar.read_text()), json.loads(vis.read_text())
    occluded = _world_index()["occlusions"]["10_05"]
    free = next(i for i in range(N) if i not in occluded)
    if kind == "bad_json":
        astar.write_text(astar.read_text()[:1000])
        return
    if kind == "missing_file":
        vis.unlink()
        return
    if kind == "not_an_object":
        a = a["moves"]
    elif kind == "moves_shape":
        a["moves"] = a["moves"][:-1]
    elif kind == "move_not_xy":
        a["moves"][5] = [1, 1]
    elif kind == "move_not_integer":
        a["moves"][5] = {"x": 1.5, "y": 1}
    elif kind == "steps_not_integer":
        a["steps"][7] = True
    elif kind == "invalid_move":
        a["moves"][free * N + free + 1] = {"x": 3, "y": 1}
    elif kind == "off_shortest_path":
        s, d, nb = _pair_off_shortest_path("10_05")
        c = grid_coordinates()
        a["moves"][s * N + d] = {"x": int(c[nb, 0] - c[s, 0]), "y": int(c[nb, 1] - c[s, 1])}
    elif kind == "zero_move_on_a_path":
        s, d, _ = _pair_off_shortest_path("10_05")
        a["moves"][s * N + d] = {"x": 0, "y": 0}
    elif kind == "move_for_an_occluded_cell":
        a["moves"][occluded[0] * N + free] = {"x": 2, "y": 0}
    elif kind == "steps_wrong":
        a["steps"][free * N + free] = 3
    elif kind == "visibility_rows":
        v = v[:-1]
    elif kind == "visibility_id":
        v[free].append(N)
    elif kind == "visibility_asymmetric":
        b = next(x for x in v[free] if x != free)
        v[free].remove(b)
    elif kind == "visibility_occluded":
        v[free].append(occluded[0])
        v[occluded[0]].append(free)
    elif kind == "visibility_self":
        v[free].remove(free)
    elif kind == "occlusions":
        (root / "cell_group" / "hexagonal.10_05.occlusions").write_text(json.dumps(occluded[1:]))
    astar.write_text(json.dumps(a))
    vis.write_text(json.dumps(v))


MALFORMED = {
    "bad_json": r"hexagonal\.10_05\.astar: not valid JSON",
    "missing_file": r"hexagonal\.10_05\.cell_visibility: no such file",
    "not_an_object": "expected a JSON object with 'moves' and 'steps'",
    "moves_shape": "'moves' must be a list of 109561 moves",
    "move_not_xy": r"moves\[5\] is \[1, 1\], not an object with 'x' and 'y'",
    "move_not_integer": "the x and y of 'moves' must be 219122 integers",
    "steps_not_integer": "'steps' must be 109561 integers",
    "invalid_move": r"invalid move \(3, 1\)",
    "off_shortest_path": "not one hop closer to dst",
    "zero_move_on_a_path": "a zero move where a path exists",
    "move_for_an_occluded_cell": "a move where src == dst, a cell is occluded or no path exists",
    "steps_wrong": "'steps' is not the hop count",
    "visibility_rows": "expected a list of 331 lists of cell ids",
    "visibility_id": r"entry \d+ must be a list of cell ids in \[0, 331\)",
    "visibility_asymmetric": "not symmetric",
    "visibility_occluded": "an occluded cell sees or is seen",
    "visibility_self": "a free cell does not see itself",
    "occlusions": "not the occluded cells micebench ships",
}


@pytest.mark.parametrize("kind", sorted(MALFORMED))
def test_malformed_files_give_clear_errors(cache, lab_copy, tmp_path, kind):
    root = tmp_path / "copy"
    shutil.copytree(lab_copy, root)
    _mutate(root, kind)
    with pytest.raises(PublishedTablesError, match=MALFORMED[kind]):
        import_world(root, "10_05")
    assert not cache.exists() or not list(cache.glob("*-published-*"))  # nothing stored
    assert tables_source("10_05") == "computed_coordinates_rule"


def test_command_line_errors(cache, lab_copy, tmp_path, capsys):
    root = tmp_path / "copy"
    shutil.copytree(lab_copy, root)
    _mutate(root, "invalid_move")
    assert main([str(root), "--worlds", "10_05", "21_05", "no_such_world"]) == 1
    captured = capsys.readouterr()
    assert "21_05: checked; equal" in captured.out
    assert "error: " in captured.err and "invalid move (3, 1)" in captured.err
    assert "unknown world 'no_such_world'" in captured.err and "2 of 3 world(s) not imported" in captured.err
    assert main([str(tmp_path / "empty")]) == 1
    assert "no published tables found under" in capsys.readouterr().err


# ---------------------------------------------------------------- properties

@pytest.fixture(scope="module")
def published_10_05():
    """10_05's published moves, steps and occlusions, and an independent hop distance (the steps of its moves)."""
    hop, _ = _fixture("10_05")
    coords = grid_coordinates()
    steps = _steps(hop)
    return coords[hop] - coords.unsqueeze(1), steps, occlusion_mask("10_05")


@settings(max_examples=25)
@given(s=st.integers(0, N - 1), d=st.integers(0, N - 1), k=st.integers(0, 6))
def test_one_changed_move_is_accepted_exactly_when_it_is_a_shortest_path_step(published_10_05, s, d, k):
    moves, steps, occluded = published_10_05
    move = (0, 0) if k == 6 else CONNECTION_PATTERN[k]
    changed = moves.clone()
    changed[s, d] = torch.tensor(move)
    coords = grid_coordinates().tolist()
    target = next((i for i, c in enumerate(coords) if c == [coords[s][0] + move[0], coords[s][1] + move[1]]), None)
    if s == d or occluded[s] or occluded[d] or steps[s, d] < 0:
        valid = move == (0, 0)
    else:
        valid = move != (0, 0) and target is not None and not occluded[target] and steps[target, d] == steps[s, d] - 1
    if valid:
        assert int(check_tables(changed, steps, occluded, pathlib.Path("x"))[s, d]) == (s if move == (0, 0) else target)
    else:
        with pytest.raises(PublishedTablesError):
            check_tables(changed, steps, occluded, pathlib.Path("x"))


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
                    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=5), c, max_size=4),
                    max_leaves=12)


@settings(max_examples=30)
@given(whole=JSON, entry=JSON, index=st.integers(0, N * N - 1))
def test_parsers_refuse_any_malformed_json_with_their_error(whole, entry, index):
    """Any JSON value as a whole file, or in place of one move, step or visibility row: the parser's own error
    (never another exception), or a result only where the value is well formed."""
    path = pathlib.Path("f")
    base = {"moves": [{"x": 0, "y": 0}] * (N * N), "steps": [0] * (N * N)}

    def integer(v):
        return type(v) is int and -2 ** 63 <= v < 2 ** 63
    move_ok = isinstance(entry, dict) and {"x", "y"} <= set(entry) and integer(entry["x"]) and integer(entry["y"])
    row_ok = isinstance(entry, list) and all(type(i) is int and 0 <= i < N for i in entry)
    cases = [(import_tables.parse_astar, whole, False), (import_tables.parse_visibility, whole, False),
             (import_tables.parse_astar, {**base, "moves": base["moves"][:index] + [entry] + base["moves"][index + 1:]},
              move_ok),
             (import_tables.parse_astar, {**base, "steps": base["steps"][:index] + [entry] + base["steps"][index + 1:]},
              integer(entry)),
             (import_tables.parse_visibility, [[]] * (index % N) + [entry] + [[]] * (N - 1 - index % N), row_ok)]
    for parse, data, ok in cases:
        with mock.patch.object(import_tables, "_read_json", return_value=data):
            if ok:
                parse(path, N)
            else:
                with pytest.raises(PublishedTablesError, match="^f: "):
                    parse(path, N)
