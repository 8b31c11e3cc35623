"""Hexagonal cellworld worlds: cells, occlusions, navigation tables and visibility, loaded from package data.

A world is the fixed 331-cell hexagonal grid (11 rings, doubled hex coordinates) plus a set of occluded cells.
Its next-hop table and cell visibility graph come from one of four sources (``World.tables_source``, decided by
:func:`tables_source`; ``World.tables_provenance`` says more: files and checksums, or the rules):

* ``"original"``: the lab's published tables, shipped packed (``data/<name>.npz``, written from the lab's files by
  ``scripts/pack_world_data.py``): 21_05 (the paper's world) and clump01_05;
* ``"imported"``: the lab's published tables of any other world, imported once from a local copy of the lab's data
  repository with ``python -m cellworld.import_tables`` (:mod:`cellworld.import_tables`: checked, then stored
  in the on-disk cache with their files' checksums);
* ``"computed_coordinates_rule"``: a numbered world (``NN_MM``) without published tables here: next hops computed
  with ``coordinates_rule``, visibility with the lab's visibility rule (:mod:`cellworld.lab_tables`);
* ``"computed_lab_current_rule"``: any other world without published tables here: next hops computed with
  ``lab_current_rule`` (the lab's current ``get_astar``), visibility with the lab's visibility rule.

Computed tables are not the lab's: how closely each rule reproduces the published tables we have is in
:mod:`cellworld.lab_tables` and ``docs/ENVIRONMENT.md``. The earlier labels ``"lab_rule"`` and ``"approximated"``
were renamed (to the two computed labels); comparing a source with them raises an error that says so.

Derived tables, all computed once per world and process (``World.load`` is cached); the computed next hops,
visibility, ``snap_free`` and LOS candidates are also cached on disk (:mod:`cellworld.table_cache`), so a world's
first load on a machine pays for them once:

* ``waypoints[src, dst, k]``: the line-of-sight-thinned path from cell ``src`` to cell ``dst`` exactly as the
  original navigation builds it (walk the next-hop chain; a cell becomes a waypoint whenever the next cell is not
  visible from the last waypoint; the last cell of the chain is always the final waypoint), padded with -1;
* ``snap_free[i, j]``: the original 1000×1000 nearest-free-cell lookup for the point ((i+½)/1000, (j+½)/1000)
  (float32 squared distance, ties to the lowest id); shipped for 21_05 (``data/lookup.npz``), computed otherwise;
* ``los_candidates[a, b, k]``: occluded cells that can block a segment between a point assigned to cell ``a``
  and a point within one robot-body radius of cell ``b``; used to make exact line of sight cheap.
"""
from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass, fields, replace
from importlib import resources

import numpy as np
import torch

from . import geometry as geo
from .geometry import grid_coordinates  # noqa: F401 (part of this module's interface)
from . import lab_tables, table_cache

#: robot body polygon vertices reach at most this far from its centre (arena units)
BODY_REACH = 0.0270
_LOOKUP = 1000


def _data_path(name: str):
    return resources.files("cellworld") / "data" / name


@functools.lru_cache(maxsize=None)
def _world_index() -> dict:
    return json.loads(_data_path("worlds.json").read_text())


def list_worlds() -> list[str]:
    """Names of all shipped hexagonal worlds (790), e.g. ``"21_05"``."""
    return sorted(_world_index()["occlusions"])


#: neighbour offsets in doubled coordinates (the original connection pattern)
CONNECTION_PATTERN = ((-2, 0), (-1, 1), (1, 1), (2, 0), (1, -1), (-1, -1))
#: where a world's tables can come from (see the module docstring)
TABLE_SOURCES = ("original", "imported", "computed_coordinates_rule", "computed_lab_current_rule")
#: labels of earlier versions and what they are called now
RENAMED_SOURCES = {"lab_rule": "computed_coordinates_rule", "approximated": "computed_lab_current_rule"}


class TablesSource(str):
    """A table source label (one of :data:`TABLE_SOURCES`), a plain string except that comparing it with a label
    of earlier versions (:data:`RENAMED_SOURCES`) raises, rather than silently being unequal."""

    def __eq__(self, other):
        if isinstance(other, str) and other in RENAMED_SOURCES:
            raise ValueError(f"table source {other!r} was renamed {RENAMED_SOURCES[other]!r} (computed tables, not "
                             f"the lab's); sources are {TABLE_SOURCES}")
        return str.__eq__(self, other)

    def __ne__(self, other):
        return not self.__eq__(other)

    __hash__ = str.__hash__


@dataclass(frozen=True)
class World:
    """One hexagonal world. Tensor fields live on ``device``; cell ids index the 331-cell grid.

    Attributes:
        name: world name, e.g. ``"21_05"``.
        coords: [331, 2] long, doubled hex coordinates.
        centres: [331, 2] float64, canonical cell centres.
        occluded: [331] bool.
        free_ids: [F] long, free cell ids in ascending order (the discrete action space; F = 295 for 21_05).
        action_of_cell: [331] long, index of a free cell in ``free_ids`` (-1 for occluded cells).
        spawn_ids: [S] long, predator spawn cells (the world's shipped list, else the documented rule).
        next_hop: [331, 331] long, next cell on the way from src to dst (src itself if none).
        visibility: [331, 331] bool, cell-to-cell visibility (empty rows for occluded cells).
        waypoints: [331, 331, W] long, LOS-thinned path cells, padded with -1.
        waypoint_count: [331, 331] long.
        snap_free: [1000, 1000] long, nearest free cell of the lookup grid.
        snap_any: [1000, 1000] long, nearest cell (free or not) of the lookup grid.
        los_candidates: [331, 331, K] long, candidate blocking occluders (index into ``occluder_centres``), -1 pad.
        occluder_centres: [O, 2] float64, centres of the occluded cells.
        tables_source: where ``next_hop`` and ``visibility`` come from, one of :data:`TABLE_SOURCES` (see the
            module docstring).
        tables_provenance: details of that source: for published tables their files and sha256 checksums, for
            computed ones the rules.
    """

    name: str
    coords: torch.Tensor
    centres: torch.Tensor
    occluded: torch.Tensor
    free_ids: torch.Tensor
    action_of_cell: torch.Tensor
    spawn_ids: torch.Tensor
    next_hop: torch.Tensor
    visibility: torch.Tensor
    waypoints: torch.Tensor
    waypoint_count: torch.Tensor
    snap_free: torch.Tensor
    snap_any: torch.Tensor
    los_candidates: torch.Tensor
    occluder_centres: torch.Tensor
    tables_source: TablesSource
    tables_provenance: dict

    @property
    def num_cells(self) -> int:
        return self.coords.shape[0]

    @property
    def num_free(self) -> int:
        return self.free_ids.shape[0]

    @property
    def device(self) -> torch.device:
        return self.centres.device

    @staticmethod
    def load(name: str = "21_05", device: str | torch.device = "cpu") -> "World":
        """Load a shipped world by name (see :func:`list_worlds`) onto ``device``."""
        return _load_world(str(name)).to(device)

    def to(self, device: str | torch.device) -> "World":
        device = torch.device(device)
        if device == self.device:
            return self
        return replace(self, **{f.name: getattr(self, f.name).to(device)
                                for f in fields(self) if isinstance(getattr(self, f.name), torch.Tensor)})

    def snap(self, xy: torch.Tensor, exact: bool = False) -> torch.Tensor:
        """Nearest free cell id of points [..., 2]: the original 1000×1000 lookup, or an exact search."""
        if exact:
            return self.free_ids[geo.nearest_centre(xy, self.centres[self.free_ids])]
        return self.snap_free[_lookup_index(xy)]

    def cell_of(self, xy: torch.Tensor) -> torch.Tensor:
        """Nearest cell id (free or occluded) of points [..., 2], via the lookup grid."""
        return self.snap_any[_lookup_index(xy)]


def _lookup_index(xy: torch.Tensor):
    ij = (xy * _LOOKUP).to(torch.long).clamp(0, _LOOKUP - 1)
    return ij[..., 0], ij[..., 1]


@functools.lru_cache(maxsize=8)
def _load_world(name: str) -> World:
    index = _world_index()
    occluded = occlusion_mask(name)
    coords = grid_coordinates()
    n = coords.shape[0]
    centres = geo.cell_centres(coords)
    free_ids = torch.nonzero(~occluded).squeeze(-1)
    if free_ids.numel() == 0:
        raise ValueError(f"world {name!r} has no free cell")
    action_of_cell = torch.full((n,), -1, dtype=torch.long)
    action_of_cell[free_ids] = torch.arange(free_ids.numel())
    occluder_centres = centres[occluded]

    source, published, provenance = _table_source(name, occluded)
    with _data_path("lookup.npz").open("rb") as f:  # shipped: computing them takes seconds
        lookup = np.load(f)
        snap_any = torch.from_numpy(lookup["snap_any"].astype(np.int64))
        shipped_free = lookup.get(f"snap_free_{name}")
        snap_free = torch.from_numpy(shipped_free.astype(np.int64)) if shipped_free is not None else None
    # what has to be computed comes from the on-disk cache (cellworld.table_cache) when it holds a valid entry
    keys = (() if published is not None else ("next_hop", "visibility")) \
        + (() if snap_free is not None else ("snap_free",)) + ("los_candidates",)
    entry = table_cache.entry_name(name)
    tables = table_cache.load(entry, occluded, keys)
    if tables is None:
        tables = {}
        if published is None:
            locations = lab_cell_locations()
            tables["next_hop"] = lab_tables.next_hop_table(coords, locations, occluded, CONNECTION_PATTERN,
                                                           provenance["next_hop_rule"])
            tables["visibility"] = lab_tables.cell_visibility(locations, occluded)
        if snap_free is None:
            tables["snap_free"] = _lookup_table(centres, free_ids, snap_any)
        tables["los_candidates"] = _los_candidates(centres, occluder_centres, snap_any)
        table_cache.store(entry, tables)
    hop_vis = published if published is not None else tables
    next_hop, visibility = hop_vis["next_hop"], hop_vis["visibility"]
    snap_free = tables.get("snap_free", snap_free)

    spawn = index["spawn_locations"].get(name)
    spawn_ids = torch.tensor(spawn, dtype=torch.long) if spawn else _default_spawn(centres, free_ids, visibility, snap_free)
    waypoints, count = _waypoint_table(next_hop, visibility)
    return World(name=name, coords=coords, centres=centres, occluded=occluded, free_ids=free_ids,
                 action_of_cell=action_of_cell, spawn_ids=spawn_ids, next_hop=next_hop, visibility=visibility,
                 waypoints=waypoints, waypoint_count=count, snap_free=snap_free, snap_any=snap_any,
                 los_candidates=tables["los_candidates"], occluder_centres=occluder_centres,
                 tables_source=TablesSource(source), tables_provenance=provenance)


def occlusion_mask(name: str) -> torch.Tensor:
    """[331] bool: the occluded cells of world ``name`` (a clear error for an unknown name)."""
    occlusions = _world_index()["occlusions"]
    if name not in occlusions:
        close = [w for w in occlusions if w.split("_")[0] == name.split("_")[0]][:10]
        raise ValueError(f"unknown world {name!r}; {len(occlusions)} worlds ship with micebench "
                         f"(see cellworld.list_worlds()){', e.g. ' + ', '.join(close) if close else ''}")
    occluded = torch.zeros(grid_coordinates().shape[0], dtype=torch.bool)
    occluded[torch.tensor(occlusions[name], dtype=torch.long)] = True
    return occluded


def tables_source(name: str) -> TablesSource:
    """Where world ``name``'s next-hop table and visibility graph come from, one of :data:`TABLE_SOURCES`: the
    lab's published tables shipped (``"original"``) or imported on this machine (``"imported"``), else computed
    (``"computed_coordinates_rule"`` for a numbered world ``NN_MM``, ``"computed_lab_current_rule"`` otherwise)."""
    return TablesSource(_table_source(name, occlusion_mask(name))[0])


def computed_rule(name: str) -> str:
    """The next-hop rule (:data:`cellworld.lab_tables.RULES`) used for world ``name`` when its tables are computed."""
    return "coordinates_rule" if re.fullmatch(r"\d\d_\d\d", name) else "lab_current_rule"


def _table_source(name: str, occluded: torch.Tensor) -> tuple[str, dict | None, dict]:
    """(source label, the published tables if shipped or imported else None, provenance) of world ``name``."""
    if _data_path(f"{name}.npz").is_file():
        with _data_path(f"{name}.npz").open("rb") as f:
            data = np.load(f)
            n = occluded.shape[0]
            tables = {"next_hop": torch.from_numpy(data["next_hop"].astype(np.int64)),
                      "visibility": torch.from_numpy(np.unpackbits(data["visibility"], axis=1, count=n).astype(bool))}
        return "original", tables, {
            "source": "original", "file": f"cellworld/data/{name}.npz",
            "from": f"paths/hexagonal.{name}.astar, graph/hexagonal.{name}.cell_visibility of "
                    "germanespinosa/cellworld_data (the lab's published files)"}
    imported = table_cache.load_published(name, occluded)
    if imported is not None:
        tables, record = imported
        return "imported", tables, {**record, "source": "imported",
                                    "file": str(table_cache.cache_dir() / table_cache.published_entry_name(name))}
    rule = computed_rule(name)
    return f"computed_{rule}", None, {"source": f"computed_{rule}", "next_hop_rule": rule,
                                      "visibility_rule": "lab visibility rule (cellworld.lab_tables.cell_visibility)"}


def lab_cell_locations() -> torch.Tensor:
    """[331, 2] float64: the lab's stored canonical cell locations (they differ from :func:`geo.cell_centres` by
    up to 7e-18, enough to flip a next-hop tie); the inputs of the lab's rules."""
    return torch.tensor(_world_index()["cell_locations"], dtype=torch.float64)


def _default_spawn(centres, free_ids, visibility, snap_free) -> torch.Tensor:
    """Spawn rule for worlds without a shipped list: free cells in the right part of the arena (x ≥ 0.4, as in
    21_05's list) that are not visible from the mouse's start cell; relaxed step by step if that is empty."""
    start = snap_free[50, 500]  # the cell of the start point (0.05, 0.5)
    right = free_ids[centres[free_ids, 0] >= 0.4]
    hidden = right[~visibility[start, right]]
    for candidate in (hidden, right, free_ids):
        if candidate.numel():
            return candidate
    return free_ids


def _lookup_table(centres: torch.Tensor, ids: torch.Tensor, nearest: torch.Tensor | None = None) -> torch.Tensor:
    """Nearest of the cells ``ids`` (ascending; float32 squared distance, ties to the lowest id) for every point
    ((i+½)/1000, (j+½)/1000) of the lookup grid; indexed [i, j] (i along x).

    ``nearest``: the same table over all cells, if known. Where it names one of ``ids`` that cell is the answer
    (no lower id of ``ids`` can tie with it, or it would have won there too). A point assigned to another cell o
    lies within reach(o) (the farthest point assigned to o) of o's centre, so only cells of ``ids`` within
    min-distance(o) + 2·reach(o) of o can be its nearest; only those are compared, with the same float32 formula.
    """
    n = centres.shape[0]
    g = (torch.arange(_LOOKUP, dtype=torch.float32) + 0.5) / _LOOKUP
    c = centres[ids].to(torch.float32)
    if nearest is None:
        i, j = torch.ones(_LOOKUP, _LOOKUP, dtype=torch.bool).nonzero(as_tuple=True)
        table = torch.empty(_LOOKUP, _LOOKUP, dtype=torch.long)
        candidates = torch.arange(ids.numel()).expand(n, -1)
        own = torch.zeros(i.numel(), dtype=torch.long)
    else:
        member = torch.zeros(n, dtype=torch.bool)
        member[ids] = True
        i, j = (~member[nearest]).nonzero(as_tuple=True)
        table = nearest.clone()
        own = nearest[i, j]
        xy = torch.stack([g[i], g[j]], -1).double()
        reach = torch.zeros(n, dtype=torch.float64).scatter_reduce(0, own, (xy - centres[own]).norm(dim=-1), "amax")
        d = torch.cdist(centres, centres[ids])  # [n, F]
        near = d <= (d.min(1).values + 2 * reach + 1e-6).unsqueeze(1)
        rank = torch.where(near, torch.arange(ids.numel()), ids.numel()).sort(1).values
        candidates = rank[:, :int(near.sum(1).max())]  # ascending positions in ids, padded with len(ids)
    c = torch.cat([c, torch.full((1, 2), torch.inf)])
    found = torch.empty(i.numel(), dtype=torch.long)
    step = max(1, 4_000_000 // candidates.shape[1])
    for k in range(0, i.numel(), step):
        cand = candidates[own[k:k + step]]                                     # [P, K]
        x, y = g[i[k:k + step]].unsqueeze(-1), g[j[k:k + step]].unsqueeze(-1)
        best = ((c[cand, 0] - x) ** 2 + (c[cand, 1] - y) ** 2).argmin(-1)
        found[k:k + step] = ids[cand.gather(1, best.unsqueeze(1)).squeeze(1)]
    table[i, j] = found
    return table


def _waypoint_table(next_hop: torch.Tensor, visibility: torch.Tensor):
    """LOS-thinned paths for all (src, dst) pairs, built for all pairs at once (see module docstring)."""
    n = next_hop.shape[0]
    src = torch.arange(n).unsqueeze(1).expand(n, n)
    dst = torch.arange(n).unsqueeze(0).expand(n, n)
    # the next-hop chain src = c0, c1, … until dst or until the next hop stops moving
    chain = [src]
    alive = src != dst
    for _ in range(n):
        if not alive.any():
            break
        nxt = next_hop[chain[-1], dst]
        alive = alive & (nxt != chain[-1])
        chain.append(torch.where(alive, nxt, chain[-1]))
        alive = alive & (chain[-1] != dst)
    chain = torch.stack(chain, -1)  # [n, n, H]; repeats its last cell once finished
    H = chain.shape[-1]
    length = 1 + (chain[..., 1:] != chain[..., :-1]).sum(-1)
    wp = torch.full((n, n, H + 1), -1, dtype=torch.long)
    count = torch.zeros(n, n, dtype=torch.long)
    ref = src.clone()
    rows = torch.arange(n * n)
    for h in range(1, H):
        step = chain[..., h]
        new = (h < length) & ~visibility[ref, step]
        last = chain[..., h - 1]
        flat = new.reshape(-1)
        wp.view(n * n, -1)[rows[flat], count.view(-1)[flat]] = last.reshape(-1)[flat]
        count += new.long()
        ref = torch.where(new, last, ref)
    final = chain.gather(-1, (length - 1).unsqueeze(-1)).squeeze(-1)
    wp.view(n * n, -1)[rows, count.view(-1)] = final.reshape(-1)
    count += 1
    width = int(count.max())
    return wp[..., :width].contiguous(), count


def _los_candidates(centres, occluder_centres, snap_any) -> torch.Tensor:
    """For every (cell a, cell b): occluders within reach of the segment between their centres, where the reach
    covers any point assigned to ``a`` and any robot-body vertex of a robot whose centre is assigned to ``b``."""
    n = centres.shape[0]
    if occluder_centres.shape[0] == 0:
        return torch.full((n, n, 1), -1, dtype=torch.long)
    # farthest arena point from the centre of the cell it is assigned to (points outside the tiling included)
    g = (torch.arange(_LOOKUP, dtype=torch.float64) + 0.5) / _LOOKUP
    xy = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1)
    inside = geo.point_in_arena(xy)
    assign = (xy - centres[snap_any]).norm(dim=-1)[inside].max().item() + 2.0 / _LOOKUP
    reach = geo.CELL_RADIUS + assign + BODY_REACH + 1e-6
    near = torch.empty(n, n, occluder_centres.shape[0], dtype=torch.bool)
    for a in range(0, n, 32):
        p = centres[a:a + 32].view(-1, 1, 1, 2)
        q = centres.view(1, -1, 1, 2)
        near[a:a + 32] = geo.point_segment_distance(occluder_centres.view(1, 1, -1, 2), p, q) <= reach
    width = max(int(near.sum(-1).max()), 1)
    order = torch.arange(occluder_centres.shape[0]).expand_as(near)
    ranked = torch.where(near, order, torch.full_like(order, 1 << 30)).sort(-1).values[..., :width]
    return torch.where(ranked < (1 << 30), ranked, torch.full_like(ranked, -1))
