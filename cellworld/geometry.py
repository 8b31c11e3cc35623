"""Vectorised arena geometry in torch.

Units are canonical arena units: the arena is the regular hexagon of circumradius 0.5 centred at (0.5, 0.5)
with vertices at 0°, 60°, …, 300° (pointed left/right, flat top and bottom). Cells are pointy-top hexagons
(vertices at 30° + k·60°) of circumradius ``CELL_RADIUS`` that tile it. Every function broadcasts over leading
batch dimensions and works on any device and floating dtype.
"""
from __future__ import annotations

import math

import torch

ARENA_CENTRE = (0.5, 0.5)
ARENA_RADIUS = 0.5
#: arena apothem (centre to flat top/bottom wall), √3/4 ≈ 0.433
ARENA_APOTHEM = ARENA_RADIUS * math.sqrt(3) / 2
#: spacing of neighbouring cell centres (flat-to-flat width of a cell), 3/64
CELL_SPACING = 3 / 64
#: cell circumradius (half the vertex-to-vertex diameter 0.0541266)
CELL_RADIUS = CELL_SPACING / math.sqrt(3)
#: cell apothem (half the flat-to-flat width)
CELL_APOTHEM = CELL_SPACING / 2

_SQRT3 = math.sqrt(3)
# Unit normals of the cell hexagon edges (0°, 60°, 120°) and its vertex directions (30°, 90°, 150°).
_CELL_NORMALS = [(math.cos(math.radians(a)), math.sin(math.radians(a))) for a in (0.0, 60.0, 120.0)]
_CELL_VERTEX_DIRS = [(math.cos(math.radians(a)), math.sin(math.radians(a))) for a in (30.0, 90.0, 150.0)]
#: slack (arena units) added to the hexagon radius in :func:`segments_hit_cells` so that exact touching (a vertex or
#: an edge) counts as a hit despite rounding; without it the outcome of touching cases depended on the rounding of
#: the direction constants (e.g. sin 120° > √3/2 by one ulp) and of the projections (p→q vs q→p)
_TOUCH = 1e-12


def grid_coordinates() -> torch.Tensor:
    """The 331 doubled hex coordinates (cx, cy) in cell-id order (sorted by cx, then cy): cx + cy even,
    |cy| ≤ 10, |cx| + |cy| ≤ 20."""
    cells = [(cx, cy) for cx in range(-20, 21) for cy in range(-10, 11)
             if (cx + cy) % 2 == 0 and abs(cx) + abs(cy) <= 20]
    return torch.tensor(cells, dtype=torch.long)


def arena_vertices(dtype=torch.float64, device=None) -> torch.Tensor:
    """The 6 arena corners, shape [6, 2], counter-clockwise from the goal-side vertex (1, 0.5)."""
    angles = torch.arange(6, dtype=dtype, device=device) * (math.pi / 3)
    return torch.stack([0.5 + 0.5 * torch.cos(angles), 0.5 + 0.5 * torch.sin(angles)], -1)


def cell_centres(coords: torch.Tensor, dtype=torch.float64) -> torch.Tensor:
    """Canonical centres of cells given their doubled hex coordinates [..., 2] (int): x = ½ + 3/128·cx,
    y = ½ + 3√3/128·cy."""
    c = coords.to(dtype)
    return torch.stack([0.5 + (3 / 128) * c[..., 0], 0.5 + (3 * _SQRT3 / 128) * c[..., 1]], -1)


def hexagon_vertices(centres: torch.Tensor, radius: float = CELL_RADIUS, rotation_deg: float = 30.0) -> torch.Tensor:
    """Vertices [..., 6, 2] of hexagons of circumradius ``radius`` centred at ``centres`` [..., 2]."""
    angles = torch.deg2rad(rotation_deg + 60.0 * torch.arange(6, dtype=centres.dtype, device=centres.device))
    offsets = radius * torch.stack([torch.cos(angles), torch.sin(angles)], -1)
    return centres.unsqueeze(-2) + offsets


def point_in_arena(xy: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """True where a point [..., 2] lies inside the arena or on its wall (shrunk by ``margin``)."""
    return distance_to_wall(xy) >= margin


def distance_to_wall(xy: torch.Tensor) -> torch.Tensor:
    """Signed distance [...] from a point to the outer arena wall: positive inside, negative outside."""
    dx = (xy[..., 0] - 0.5).abs()
    dy = (xy[..., 1] - 0.5).abs()
    flat = ARENA_APOTHEM - dy
    # slanted walls: normal (√3/2, 1/2) at distance ARENA_APOTHEM from the centre
    slanted = ARENA_APOTHEM - (0.5 * _SQRT3 * dx + 0.5 * dy)
    return torch.minimum(flat, slanted)


def segments_hit_cells(p: torch.Tensor, q: torch.Tensor, centres: torch.Tensor,
                       radius: float = CELL_RADIUS) -> torch.Tensor:
    """Exact test of segments [p, q] against closed pointy-top cell hexagons (touching counts as a hit).

    Separating-axis theorem: a segment and a convex hexagon are disjoint iff they are strictly separated along
    one of the hexagon's three edge normals or along the segment's normal. ``p``, ``q`` and ``centres`` broadcast
    against each other ([..., 2]); returns a bool tensor of the broadcast batch shape.
    """
    px, py = p.unbind(-1)
    qx, qy = q.unbind(-1)
    cx, cy = centres.unbind(-1)
    return _segments_hit_cells_xy(px - cx, py - cy, qx - cx, qy - cy, radius)


def _segments_hit_cells_xy(ux, uy, wx, wy, radius: float) -> torch.Tensor:
    """:func:`segments_hit_cells` on endpoint coordinates relative to the hexagon centre."""
    radius = radius + _TOUCH
    apothem = radius * _SQRT3 / 2
    separated = None
    for nx, ny in _CELL_NORMALS:
        a = ux * nx + uy * ny
        b = wx * nx + wy * ny
        sep = (torch.minimum(a, b) > apothem) | (torch.maximum(a, b) < -apothem)
        separated = sep if separated is None else separated | sep
    mx, my = uy - wy, wx - ux  # the segment's normal (q - p rotated by 90°)
    s = (ux * mx + uy * my).abs()
    extent = None
    for vx, vy in _CELL_VERTEX_DIRS:
        e = (vx * mx + vy * my).abs()
        extent = e if extent is None else torch.maximum(extent, e)
    return ~(separated | (s > radius * extent))


def line_of_sight(p: torch.Tensor, q: torch.Tensor, occluder_centres: torch.Tensor) -> torch.Tensor:
    """Exact line of sight: True where the segment [p, q] ([..., 2]) meets none of the occluded cell hexagons
    (centres [K, 2]). The arena is convex, so its walls never block sight."""
    if occluder_centres.numel() == 0:
        return torch.ones(torch.broadcast_shapes(p.shape, q.shape)[:-1], dtype=torch.bool, device=p.device)
    hit = segments_hit_cells(p.unsqueeze(-2), q.unsqueeze(-2), occluder_centres)
    return ~hit.any(-1)


def point_in_cells(xy: torch.Tensor, centres: torch.Tensor, radius: float = CELL_RADIUS) -> torch.Tensor:
    """True where a point [..., 2] lies in (or on) any of the cell hexagons with centres [K, 2]."""
    return segments_hit_cells(xy.unsqueeze(-2), xy.unsqueeze(-2), centres, radius).any(-1)


def nearest_centre(xy: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """Index (long [...]) of the nearest of ``centres`` [K, 2] to each point [..., 2]; ties go to the lowest index."""
    d2 = ((xy.unsqueeze(-2) - centres) ** 2).sum(-1)
    return d2.argmin(-1)


class CentreGrid:
    """:func:`nearest_centre` for many points, with the same result bit for bit: a square grid of buckets
    (side ``bucket``, arena units) lists for each bucket, in ascending order, every centre that can be nearest to
    a point of it (its distance to the bucket is at most the bucket's smallest farthest-corner distance, with a
    relative slack of 64 eps of the centres' dtype, far above the rounding of d²), so a point is compared with a
    handful of centres instead of all K, by the same float arithmetic and tie rule. The grid spans the centres' bounding box widened by ``margin`` (arena units;
    0.1 takes in the origin, where padded trajectory steps lie); points beyond it and non-finite ones go to
    :func:`nearest_centre`. Built in milliseconds; reuse one for many calls."""

    def __init__(self, centres: torch.Tensor, bucket: float = 0.02, margin: float = 0.1):
        self.centres, self.bucket = centres, bucket
        c = centres.to(torch.float64).cpu()
        self.lo = c.min(0).values - margin
        self.n = (((c.max(0).values + margin - self.lo) / bucket).ceil().long() + 1).tolist()
        slack = 1e-9 * bucket                                   # each bucket widened: a point rounded into it
        d_min, d_max = [], []                                   # lies within the widened box
        for axis in (0, 1):
            a = self.lo[axis] + torch.arange(self.n[axis], dtype=torch.float64) * bucket - slack   # [n]
            b = a + bucket + 2 * slack
            x = c[:, axis]                                                                         # [K]
            d_min.append((a[:, None] - x).clamp_min(0) + (x - b[:, None]).clamp_min(0))            # [n, K]
            d_max.append(torch.maximum((x - a[:, None]).abs(), (x - b[:, None]).abs()))
        near2 = d_min[0][:, None] ** 2 + d_min[1][None] ** 2                                       # [nx, ny, K]
        far2 = (d_max[0][:, None] ** 2 + d_max[1][None] ** 2).amin(-1, keepdim=True)               # [nx, ny, 1]
        cand = near2 <= far2 * (1 + 64 * torch.finfo(centres.dtype).eps)   # d² rounds within a few eps
        k = len(c)
        ids = torch.where(cand, torch.arange(k), k).sort(-1).values                                 # ascending
        self.table = ids[..., :int(cand.sum(-1).max())].to(centres.device)                          # [nx, ny, C]
        self._padded = torch.cat([centres, torch.full_like(centres[:1], math.inf)])                 # row k: none

    def __call__(self, xy: torch.Tensor) -> torch.Tensor:
        """Index (long [...]) of the nearest centre to each point [..., 2]; ties go to the lowest index."""
        flat = xy.reshape(-1, 2)
        ij = torch.floor((flat.to(torch.float64) - self.lo.to(flat.device)) / self.bucket)
        n = torch.tensor(self.n, dtype=torch.float64, device=flat.device)
        inside = ((ij >= 0) & (ij < n)).all(-1)
        out = torch.empty(flat.shape[0], dtype=torch.long, device=flat.device)
        ij = ij[inside].long()
        ids = self.table[ij[:, 0], ij[:, 1]]                                                      # [N, C]
        d2 = ((flat[inside].unsqueeze(-2) - self._padded[ids]) ** 2).sum(-1)
        out[inside] = ids.gather(-1, d2.argmin(-1, keepdim=True)).squeeze(-1)
        if not bool(inside.all()):
            out[~inside] = nearest_centre(flat[~inside], self.centres)
        return out.view(xy.shape[:-1])


def point_segment_distance(c: torch.Tensor, p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from points ``c`` to segments [p, q] (all [..., 2], broadcast)."""
    cx, cy = c.unbind(-1)
    px, py = p.unbind(-1)
    qx, qy = q.unbind(-1)
    dx, dy = qx - px, qy - py
    ex, ey = cx - px, cy - py
    t = ((ex * dx + ey * dy) / (dx * dx + dy * dy).clamp_min(1e-30)).clamp(0, 1)
    ox, oy = ex - t * dx, ey - t * dy
    return torch.sqrt(ox * ox + oy * oy)


def wrap_degrees(angle: torch.Tensor) -> torch.Tensor:
    """Wrap angles in degrees to [-180, 180)."""
    wrapped = torch.remainder(angle + 180.0, 360.0) - 180.0
    # remainder of a tiny negative value rounds up to 360 (e.g. -180.00001 in float32 gave 180)
    return torch.where(wrapped >= 180.0, wrapped - 360.0, wrapped)
