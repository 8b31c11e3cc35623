"""Computed next-hop tables and cell visibility graphs, built with the rules of the lab's C++ ``cell_world``.

These are *computed* tables: they are what the env uses for a world whose published tables (the lab's own
``paths/hexagonal.<world>.astar`` and ``graph/hexagonal.<world>.cell_visibility``) are neither shipped nor
imported (:mod:`cellworld.import_tables`). Both tables are built for all cell pairs at once in torch (float64
where the lab used doubles).

* **Next hop**: from ``src`` towards ``dst`` take a neighbour one BFS hop closer to ``dst`` whose distance to
  ``dst`` is smallest; neighbours are scanned in a fixed order and only a strictly smaller distance replaces the
  current choice (exact ties keep the earlier neighbour). Two rules (:data:`RULES`):

  - ``"lab_current_rule"``: the rule of the lab's current source (``Paths::get_astar``): Euclidean distance
    between the lab's stored float64 cell locations (``sqrt(dy² + dx²)``), neighbours in the graph's connection
    order (the connection pattern's). It reproduces the published table of 21_05 on every pair, clump01_05's
    on 98.4 % of the pairs of distinct free cells and the numbered worlds 00_00 … 15_05 on 70–90 % of them
    (``tests/test_lab_tables.py``): the published files were written by different versions of the lab's code.
  - ``"coordinates_rule"``: distance in doubled hex coordinates (``dx² + dy²``, integers, so exact), neighbours
    in the order (-1,-1), (1,1), (-1,1), (1,-1), (-2,0), (2,0). We did not find this version's source; the metric
    and the order are what the published tables of 00_00, 00_09, 05_05, 10_05 and 15_05 show (it reproduces all
    five on every pair; every choice there is the nearest candidate in this metric, and the order is the only
    one consistent with all ties).

  The names of earlier versions, ``"locations"`` and ``"coordinates"``, still work. Pairs without a path (and
  occluded cells, and ``src == dst``) keep ``src`` (the lab's move (0, 0)).
* **Cell visibility** (``Coordinates_visibility::create_graph`` with ``Polygon::is_between``): for each pair
  ``s < d`` of free cells, ``d`` is hidden from ``s`` when some occluder hexagon is "between" them: the segment is
  at least as long as the distance to the occluder's centre minus its radius, and one of its vertices nearer than
  ``d`` lies on the other side of the sight line than the centre with the two angles summing to less than π
  (angles are the lab's ``atan2(dx, dy)``, normalised to [0, 2π)). The hexagon's rotation is 30° converted to
  radians twice, as in the lab's code. This is looser than exact line of sight where the segment touches an
  occluder (it then counts as visible). Every free cell sees itself; the graph is mirrored from ``s < d``.
  It reproduces the published graphs of all seven worlds whose files we have.
"""
from __future__ import annotations

import math

import torch

#: neighbour scan orders of the two next-hop rules, as indices into the connection pattern
#: ((-2,0), (-1,1), (1,1), (2,0), (1,-1), (-1,-1))
SCAN_ORDER = {"lab_current_rule": (0, 1, 2, 3, 4, 5), "coordinates_rule": (5, 2, 1, 4, 0, 3)}
RULES = tuple(SCAN_ORDER)
#: the rules' names in earlier versions
RULE_ALIASES = {"locations": "lab_current_rule", "coordinates": "coordinates_rule"}
#: the lab's cell hexagon: ``cell_transformation`` size (diameter) and rotation (degrees) of the canonical world
CELL_SIZE = 0.05412658773652734
CELL_ROTATION_DEG = 30.0
_TWO_PI = 2.0 * math.pi


def neighbour_table(coords: torch.Tensor, occluded: torch.Tensor, pattern) -> torch.Tensor:
    """[n, 6] long: the free neighbour of each free cell at each pattern offset (-1 where none)."""
    key = coords[:, 0] * 1000 + coords[:, 1]
    offsets = torch.tensor(pattern, dtype=coords.dtype)
    target = (coords.unsqueeze(1) + offsets) @ torch.tensor([1000, 1], dtype=coords.dtype)  # [n, 6]
    order = key.argsort()
    pos = torch.searchsorted(key[order], target).clamp_max(key.numel() - 1)
    j = order[pos]
    ok = (key[j] == target) & ~occluded[j] & ~occluded.unsqueeze(1)
    return torch.where(ok, j, torch.full_like(j, -1))


def hop_distances(neigh: torch.Tensor, occluded: torch.Tensor) -> torch.Tensor:
    """[n, n] long BFS hop counts on the free-cell graph (``n + 1`` where unreachable or occluded)."""
    n = neigh.shape[0]
    ok = neigh >= 0
    adj = torch.zeros(n, n, dtype=torch.float32)
    adj[torch.arange(n).unsqueeze(1).expand(n, 6)[ok], neigh[ok]] = 1.0
    dist = torch.full((n, n), n + 1, dtype=torch.long)
    reach = torch.diag((~occluded).float())
    dist[reach.bool()] = 0
    for k in range(1, n):
        reach = ((reach + reach @ adj) > 0).float()
        new = reach.bool() & (dist > n)
        if not new.any():
            break
        dist[new] = k
    return dist


def next_hop_table(coords: torch.Tensor, locations: torch.Tensor, occluded: torch.Tensor, pattern,
                   rule: str) -> torch.Tensor:
    """[n, n] long next cell from src to dst under the next-hop rule ``rule`` (see module docstring)."""
    rule = RULE_ALIASES.get(rule, rule)
    if rule not in SCAN_ORDER:
        raise ValueError(f"unknown next-hop rule {rule!r}; one of {list(RULES)} (or the earlier names "
                         f"{list(RULE_ALIASES)})")
    n = coords.shape[0]
    neigh = neighbour_table(coords, occluded, pattern)
    dist = hop_distances(neigh, occluded)
    ok = neigh >= 0
    nb = neigh.clamp_min(0)
    on_path = ok.unsqueeze(-1) & (dist[nb] == dist.unsqueeze(1) - 1) & (dist <= n).unsqueeze(1)  # [n, 6, n]
    if rule == "lab_current_rule":
        delta = locations[nb].unsqueeze(2) - locations.view(1, 1, n, 2)  # [n, 6, n, 2]
        metric = torch.sqrt(delta[..., 1] * delta[..., 1] + delta[..., 0] * delta[..., 0])
    else:
        delta = (coords[nb].unsqueeze(2) - coords.view(1, 1, n, 2)).double()
        metric = delta[..., 0] * delta[..., 0] + delta[..., 1] * delta[..., 1]
    src = torch.arange(n).unsqueeze(1).expand(n, n)
    best = torch.full((n, n), math.inf, dtype=torch.float64)
    hop = src.clone()
    for k in SCAN_ORDER[rule]:
        better = on_path[:, k] & (metric[:, k] < best)
        best = torch.where(better, metric[:, k], best)
        hop = torch.where(better, nb[:, k:k + 1].expand(n, n), hop)
    return hop


def _atan(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """The lab's angle of a direction, normalised to [0, 2π): atan2(dx, dy), measured from the y axis."""
    a = torch.atan2(dx, dy)
    return torch.where(a < 0, a + _TWO_PI, a)


def _angle_difference(a1: torch.Tensor, a2: torch.Tensor) -> torch.Tensor:
    hi, lo = torch.maximum(a1, a2), torch.minimum(a1, a2)
    d = hi - lo
    return torch.where(d < math.pi, d, lo + _TWO_PI - hi)


def _direction(a1: torch.Tensor, a2: torch.Tensor) -> torch.Tensor:
    """+1 / -1: the side of a2 relative to a1 (the lab's ``direction``)."""
    base = torch.where(a1 > a2, 1, -1)
    return torch.where((a1 - a2).abs() < math.pi, base, -base)


def hexagon_vertices(centres: torch.Tensor) -> torch.Tensor:
    """[O, 6, 2] vertices of the lab's occluder polygons (``Polygon`` with the double radian conversion)."""
    radius = CELL_SIZE / 2
    theta, inc = math.radians(math.radians(CELL_ROTATION_DEG)), math.radians(360.0 / 6)
    angles = []
    for _ in range(6):
        angles.append(theta)
        theta += inc
    a = torch.tensor(angles, dtype=torch.float64)
    return centres.unsqueeze(1) + radius * torch.stack([torch.sin(a), torch.cos(a)], -1)


def cell_visibility(locations: torch.Tensor, occluded: torch.Tensor, chunk: int = 48) -> torch.Tensor:
    """[n, n] bool cell visibility graph under the lab's rule (see module docstring).

    The lab's test runs only on (source, destination, occluder) triples whose sight line passes within the
    occluder's circumradius (plus rounding slack) of its centre: a vertex on the far side of the line from the
    centre implies that, so the other triples cannot block and skipping them changes nothing.
    """
    n = locations.shape[0]
    free = ~occluded
    centres = locations[occluded]  # [O, 2]
    radius = CELL_SIZE / 2
    verts = hexagon_vertices(centres)  # [O, 6, 2]
    blocked = torch.zeros(n, n, dtype=torch.bool)
    for s0 in range(0, n, chunk):
        src = locations[s0:s0 + chunk].view(-1, 1, 1, 2)                        # [S, 1, 1, 2]
        to_dst = (locations.view(1, -1, 1, 2) - src).squeeze(2)                # [S, n, 2]
        to_ctr = (centres.view(1, 1, -1, 2) - src).squeeze(1)                  # [S, O, 2]
        dist = torch.sqrt(to_dst[..., 1] ** 2 + to_dst[..., 0] ** 2)           # [S, n]
        d_ctr = torch.sqrt(to_ctr[..., 1] ** 2 + to_ctr[..., 0] ** 2)          # [S, O]
        cross = to_dst[..., 0].unsqueeze(-1) * to_ctr[..., 1].unsqueeze(1) \
            - to_dst[..., 1].unsqueeze(-1) * to_ctr[..., 0].unsqueeze(1)       # [S, n, O]
        near = (cross.abs() <= (radius * (1 + 1e-9) + 1e-12) * dist.unsqueeze(-1)) \
            & ~(dist.unsqueeze(-1) < d_ctr.unsqueeze(1) - radius)
        i, d, o = near.nonzero(as_tuple=True)
        theta = _atan(to_dst[i, d, 0], to_dst[i, d, 1]).unsqueeze(-1)          # [T, 1]
        t_ctr = _atan(to_ctr[i, o, 0], to_ctr[i, o, 1]).unsqueeze(-1)
        to_v = verts[o] - src.view(-1, 2)[i].unsqueeze(1)                       # [T, 6, 2]
        t_v = _atan(to_v[..., 0], to_v[..., 1])
        hit = ((torch.sqrt(to_v[..., 1] ** 2 + to_v[..., 0] ** 2) < dist[i, d].unsqueeze(-1))
               & (_direction(theta, t_ctr) == -_direction(theta, t_v))
               & (_angle_difference(theta, t_ctr) + _angle_difference(theta, t_v) < math.pi)).any(-1)
        blocked[s0:s0 + chunk].index_put_((i[hit], d[hit]), torch.ones((), dtype=torch.bool))
    upper = torch.triu(torch.ones(n, n, dtype=torch.bool), 1)
    vis = ~torch.where(upper, blocked, blocked.T)  # the lab tests s < d only and mirrors
    vis &= free.unsqueeze(0) & free.unsqueeze(1)
    vis.diagonal().copy_(free)
    return vis
