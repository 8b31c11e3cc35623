"""Import the lab's published next-hop tables and cell visibility graphs: a one-time step per machine and world.

    python -m cellworld.import_tables <path to a local copy of germanespinosa/cellworld_data> [--worlds 00_05 20_05]

The lab publishes, for some worlds, the tables its own environment loads (JSON, in the data repository's layout):
``paths/hexagonal.<world>.astar`` (``moves``: one ``{"x", "y"}`` move in doubled hex coordinates per cell pair,
at index src·331 + dst; ``steps``: the hops along those moves, -1 where they do not reach dst) and
``graph/hexagonal.<world>.cell_visibility`` (for each cell, the ids of the cells visible from it). Without
``--worlds`` every world with an ``.astar`` file in the copy is imported.

Checks, against the world's occlusions as micebench ships them (a failure is an error naming the file and the
first offending cell pair; nothing is stored for that world):

* the JSON has the lab's shapes: 331² moves of integer x and y, 331² integer steps, 331 lists of cell ids;
* where the copy has ``cell_group/hexagonal.<world>.occlusions``, it equals the shipped occlusions;
* every move is (0, 0) or one of the six neighbour offsets and lands on a free cell; it is (0, 0) exactly for
  src == dst, occluded src or dst, and pairs without a path;
* shortest paths: every other move goes to a neighbour one BFS hop closer to dst, so following the moves walks
  a shortest path; ``steps`` is 0 on the diagonal, the BFS hop count where a path exists and -1 elsewhere;
* visibility: occluded cells see nothing and are seen by none, every free cell sees itself, and it is symmetric.

Stored: the tables, packed (int16 next hops, bit-packed visibility), in the world-table cache
(:mod:`cellworld.table_cache`), with a record of their source: the files' paths and sha256 checksums, the import
time and, for information, the share of the pairs of distinct free cells on which the computed rules agree with
them. From then on ``World.load`` uses them (``tables_source == "imported"``) in preference to computed tables.
The worlds whose published tables ship with micebench (21_05, clump01_05) keep the shipped ones: importing them
only checks the files and reports whether they equal the shipped tables.
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import pathlib
import sys

import numpy as np
import torch

from . import lab_tables, table_cache
from .world import CONNECTION_PATTERN, _load_world, _table_source, grid_coordinates, lab_cell_locations, occlusion_mask


class PublishedTablesError(ValueError):
    """A published file that is missing, malformed or fails a check (the message names the file)."""


def _read_json(path: pathlib.Path):
    if not path.is_file():
        raise PublishedTablesError(f"{path}: no such file")
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PublishedTablesError(f"{path}: not valid JSON ({e})") from None


def _first(mask: torch.Tensor) -> str:
    """'N pairs, first src s -> dst d' for a [n, n] bool mask."""
    s, d = mask.nonzero()[0].tolist()
    return f"{int(mask.sum())} pair(s), the first src {s} -> dst {d}"


def _integers(values, what: str, path: pathlib.Path, count: int) -> np.ndarray:
    """int64 array of a list of ``count`` JSON integers (booleans and numbers beyond int64 are refused)."""
    if not (isinstance(values, list) and len(values) == count and all(type(v) is int for v in values)
            and all(-2 ** 63 <= v < 2 ** 63 for v in values)):
        raise PublishedTablesError(f"{path}: {what} must be {count} integers")
    return np.array(values, dtype=np.int64)


def parse_astar(path: pathlib.Path, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """([n, n, 2] long moves, [n, n] long steps) of a published ``.astar`` file."""
    data = _read_json(path)
    if not isinstance(data, dict) or not {"moves", "steps"} <= set(data):
        raise PublishedTablesError(f"{path}: expected a JSON object with 'moves' and 'steps'")
    moves = data["moves"]
    if not isinstance(moves, list) or len(moves) != n * n:
        raise PublishedTablesError(f"{path}: 'moves' must be a list of {n * n} moves (one per cell pair), got "
                                   f"{len(moves) if isinstance(moves, list) else type(moves).__name__}")
    try:
        xy = [(m["x"], m["y"]) for m in moves]
    except (TypeError, KeyError):
        bad = next(i for i, m in enumerate(moves) if not (isinstance(m, dict) and {"x", "y"} <= set(m)))
        raise PublishedTablesError(f"{path}: moves[{bad}] is {moves[bad]!r}, not an object with 'x' and 'y'") from None
    xy = _integers([v for pair in xy for v in pair], "the x and y of 'moves'", path, 2 * n * n)
    steps = _integers(data["steps"], "'steps'", path, n * n)
    return torch.from_numpy(xy).view(n, n, 2), torch.from_numpy(steps).view(n, n)


def parse_visibility(path: pathlib.Path, n: int) -> torch.Tensor:
    """[n, n] bool visibility of a published ``.cell_visibility`` file."""
    data = _read_json(path)
    if not isinstance(data, list) or len(data) != n:
        raise PublishedTablesError(f"{path}: expected a list of {n} lists of cell ids (one per cell), got "
                                   f"{len(data) if isinstance(data, list) else type(data).__name__}")
    vis = torch.zeros(n, n, dtype=torch.bool)
    for a, ids in enumerate(data):
        if not (isinstance(ids, list) and all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n
                                              for i in ids)):
            raise PublishedTablesError(f"{path}: entry {a} must be a list of cell ids in [0, {n}), got {ids!r:.80}")
        vis[a, ids] = True
    return vis


def check_tables(moves: torch.Tensor, steps: torch.Tensor, occluded: torch.Tensor, astar: pathlib.Path
                 ) -> torch.Tensor:
    """The [n, n] next-hop table of published ``moves`` after the checks of the module docstring (raises
    :class:`PublishedTablesError` naming ``astar`` on the first failure)."""
    coords = grid_coordinates()
    n = coords.shape[0]
    offsets = torch.tensor(CONNECTION_PATTERN)
    which = (moves.unsqueeze(2) == offsets).all(-1)                     # [n, n, 6]
    zero = (moves == 0).all(-1)
    bad = ~(zero | which.any(-1))
    if bad.any():
        s, d = bad.nonzero()[0].tolist()
        raise PublishedTablesError(f"{astar}: invalid move {tuple(moves[s, d].tolist())} (not (0, 0) or a neighbour "
                                   f"offset {CONNECTION_PATTERN}): {_first(bad)}")
    grid = lab_tables.neighbour_table(coords, torch.zeros(n, dtype=torch.bool), CONNECTION_PATTERN)  # [n, 6]
    src = torch.arange(n).unsqueeze(1).expand(n, n)
    target = grid[src, which.float().argmax(-1)]
    hop = torch.where(zero, src, target)
    for mask, what in ((~zero & (target < 0), "moves off the grid"),
                       (~zero & (target >= 0) & occluded[target.clamp_min(0)], "moves into an occluded cell")):
        if mask.any():
            raise PublishedTablesError(f"{astar}: {what}: {_first(mask)}")
    dist = lab_tables.hop_distances(lab_tables.neighbour_table(coords, occluded, CONNECTION_PATTERN), occluded)
    eye = torch.eye(n, dtype=torch.bool)
    path = (dist <= n) & ~eye
    for mask, what in ((zero & path, "a zero move where a path exists"),
                       (~zero & ~path, "a move where src == dst, a cell is occluded or no path exists"),
                       (path & (dist[hop, torch.arange(n)] != dist - 1),
                        "a move that is not one hop closer to dst (not on a shortest path)")):
        if mask.any():
            raise PublishedTablesError(f"{astar}: {what}: {_first(mask)}")
    expected = torch.where(eye, 0, torch.where(path, dist, -1))
    if not torch.equal(steps, expected):
        raise PublishedTablesError(f"{astar}: 'steps' is not the hop count along the moves (0 for src == dst, -1 "
                                   f"without a path): {_first(steps != expected)}")
    return hop


def check_visibility(vis: torch.Tensor, occluded: torch.Tensor, path: pathlib.Path) -> None:
    """Raise :class:`PublishedTablesError` naming ``path`` unless ``vis`` is consistent with the occlusions."""
    free = ~occluded
    involved = occluded.unsqueeze(0) | occluded.unsqueeze(1)
    for mask, what in ((vis & involved, "an occluded cell sees or is seen"),
                       (torch.diag(free & ~vis.diagonal()), "a free cell does not see itself"),
                       (vis & ~vis.T, "not symmetric: a sees b but b does not see a")):
        if mask.any():
            raise PublishedTablesError(f"{path}: {what}: {_first(mask)}")


def _sha256(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def import_world(root: str | pathlib.Path, world: str) -> str:
    """Check world ``world``'s published files under ``root`` and store them in the cache (see the module
    docstring); returns a one-line report. Raises :class:`PublishedTablesError`."""
    root = pathlib.Path(root)
    try:
        occluded = occlusion_mask(world)  # published tables are checked against the shipped occlusions
    except ValueError as e:
        raise PublishedTablesError(str(e)) from None
    n = occluded.shape[0]
    shipped_occlusions = occluded.nonzero().flatten().tolist()
    astar = root / "paths" / f"hexagonal.{world}.astar"
    visibility = root / "graph" / f"hexagonal.{world}.cell_visibility"
    occlusions = root / "cell_group" / f"hexagonal.{world}.occlusions"
    if occlusions.is_file():
        theirs = _read_json(occlusions)
        if not (isinstance(theirs, list) and all(type(i) is int for i in theirs)
                and sorted(theirs) == shipped_occlusions):
            raise PublishedTablesError(f"{occlusions}: not the occluded cells micebench ships for world {world!r}; "
                                       "the tables would belong to another layout")
    moves, steps = parse_astar(astar, n)
    vis = parse_visibility(visibility, n)
    next_hop = check_tables(moves, steps, occluded, astar)
    check_visibility(vis, occluded, visibility)

    source, shipped, _ = _table_source(world, occluded)
    if source == "original":
        differ = (shipped["next_hop"] != next_hop) | (shipped["visibility"] != vis)
        if differ.any():
            raise PublishedTablesError(f"{astar}, {visibility}: valid, but they differ from the published tables "
                                       f"shipped with micebench on {_first(differ)}; the shipped ones are kept")
        return f"{world}: checked; equal to the published tables shipped with micebench (kept, nothing stored)"
    free_pairs = ~(occluded.unsqueeze(0) | occluded.unsqueeze(1)) & ~torch.eye(n, dtype=torch.bool)
    locations = lab_cell_locations()
    agreement = {rule: round(100 * (lab_tables.next_hop_table(grid_coordinates(), locations, occluded,
                                                               CONNECTION_PATTERN, rule) == next_hop)[free_pairs]
                             .double().mean().item(), 2) for rule in lab_tables.RULES}
    agreement["visibility_rule"] = round(100 * (lab_tables.cell_visibility(locations, occluded) == vis)[free_pairs]
                                         .double().mean().item(), 2)
    record = {"astar": str(astar.resolve()), "astar_sha256": _sha256(astar),
              "cell_visibility": str(visibility.resolve()), "cell_visibility_sha256": _sha256(visibility),
              "imported_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "checked": "shapes, occlusions, moves, shortest paths, steps, visibility consistency and symmetry",
              "computed_rules_agree_pct": agreement}
    file = table_cache.store_published(world, {"next_hop": next_hop, "visibility": vis}, record)
    if file is None:
        raise PublishedTablesError(f"{world}: checked, but the world-table cache {table_cache.cache_dir()} cannot "
                                   "be written (see the warning above; MICEBENCH_CACHE_DIR selects another)")
    _load_world.cache_clear()  # this process's World.load now sees the imported tables
    agree = ", ".join(f"{k} {v:g} %" for k, v in agreement.items())
    return f"{world}: checked and imported into {file} (computed rules agree on: {agree})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cellworld.import_tables", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=pathlib.Path, help="a local copy of the lab's data repository (cellworld_data)")
    ap.add_argument("--worlds", nargs="+", help="worlds to import (default: every world with an .astar file)")
    args = ap.parse_args(argv)
    worlds = args.worlds or sorted(p.name[len("hexagonal."):-len(".astar")]
                                   for p in (args.root / "paths").glob("hexagonal.*.astar"))
    if not worlds:
        print(f"no published tables found under {args.root} (expected paths/hexagonal.<world>.astar and "
              "graph/hexagonal.<world>.cell_visibility)", file=sys.stderr)
        return 1
    failed = 0
    for world in worlds:
        try:
            print(import_world(args.root, world), flush=True)
        except PublishedTablesError as e:
            failed += 1
            print(f"error: {e}", file=sys.stderr, flush=True)
    if failed:
        print(f"{failed} of {len(worlds)} world(s) not imported", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
