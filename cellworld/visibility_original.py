"""The original's approximate visibility, replicated bit for bit: ``visibility="original"``.

cellworld_game 0.0.193 decides ``predator_visible`` with a visibility *polygon* of the prey, built in float32
torch code: one ray at every vertex angle of the occluders and the arena (and ±0.001 rad beside each), each ray
ending on the side whose *midpoint* is nearest among the sides whose angular span it crosses (arena walls count
as 1 farther, so they come last); rays that end on the same side as both neighbours are dropped; the predator is
visible when the polygon contains (crossing-number test) at least one vertex of the robot body. Occluder hexagons
share vertices (merged within 0.001) and their shared sides are dropped.

It is an approximation of true line of sight (a side's midpoint can be nearer than the side the ray really hits)
and costs about 470 rays × 190 sides per env and model step, so it is for replaying the original exactly, not for
training: with it (and ``substeps="drift"``, ``rng="python"``, ``carry_controls_across_reset=True``) the
recorded predator episodes are reproduced bit for bit (tests/test_fidelity.py). Vectorised over envs.
"""
from __future__ import annotations

import math

import torch

_CELL_DIAMETER = 0.05412658773652734  # world_implementation cell_transformation size


def _hexagon(centre, diameter: float, angle_deg: float) -> list[tuple[float, float]]:
    """The original's ``create_hexagon`` (float64), stored as float32 like its polygon class."""
    r, rot = diameter / 2, math.radians(angle_deg + 90)
    pts = [(centre[0] + r * math.cos(math.radians(60 * i) + rot), centre[1] + r * math.sin(math.radians(60 * i) + rot))
           for i in range(6)]
    return [tuple(torch.tensor(p, dtype=torch.float32).tolist()) for p in pts]


def _sides(polygons):
    """Merged vertices (within 0.001), the outer sides (shared sides dropped) and their midpoints."""
    vertices, sides, shared = [], [], set()

    def vertex(v):
        for i, u in enumerate(vertices):
            if math.hypot(u[0] - v[0], u[1] - v[1]) <= .001:
                return i
        vertices.append(v)
        return len(vertices) - 1

    for poly in polygons:
        ring = [vertex(p) for p in poly]
        for a, b in zip(ring, ring[1:] + ring[:1]):
            k = next((i for i, (x, y) in enumerate(sides) if (x, y) in ((a, b), (b, a))), -1)
            if k == -1:
                sides.append((a, b))
            else:
                shared.add(k)
    kept = [s for i, s in enumerate(sides) if i not in shared]
    mids = [((vertices[a][0] + vertices[b][0]) / 2, (vertices[a][1] + vertices[b][1]) / 2) for a, b in kept]
    return vertices, kept, mids


class OriginalVisibility:
    """``predator_visible(prey_xy, robot_vertices)`` of the original for N envs (float32)."""

    def __init__(self, occluder_centres: torch.Tensor, device):
        f32 = dict(dtype=torch.float32, device=device)
        parts = []
        for polys, extra in (([_hexagon(c, _CELL_DIAMETER, 300) for c in occluder_centres.tolist()], 0.0),
                             ([_hexagon((0.5, 0.5), 1.0, 270)], 1.0)):
            v, s, m = _sides(polys)
            parts.append((torch.tensor(v, **f32).view(-1, 2), torch.tensor(s, dtype=torch.long, device=device).view(-1, 2),
                          torch.tensor(m, **f32).view(-1, 2), extra))
        self.parts = parts

    def visible(self, prey_xy: torch.Tensor, robot_vertices: torch.Tensor) -> torch.Tensor:
        """prey_xy [N, 2], robot_vertices [N, V, 2] -> [N] bool."""
        src = prey_xy.to(torch.float32)
        n = src.shape[0]
        angles, spans, ends, dists = [], [], [], []
        for verts, sides, mids, extra in self.parts:
            d = verts.unsqueeze(0) - src.unsqueeze(1)
            a = torch.atan2(d[..., 1], d[..., 0])  # [N, Vp]
            angles.append(a)
            norm = (a + torch.pi) % (2 * torch.pi) - torch.pi
            spans.append(torch.stack([norm[:, sides[:, 0]], norm[:, sides[:, 1]]], -1))  # [N, Sp, 2]
            ends.append(torch.stack([verts[sides[:, 0]], verts[sides[:, 1]]], 1))  # [Sp, 2, 2]
            dists.append(torch.sum((mids.unsqueeze(0) - src.unsqueeze(1)) ** 2, dim=-1) + extra)
        a = torch.cat(angles, 1)
        span, end, dist = torch.cat(spans, 1), torch.cat(ends, 0), torch.cat(dists, 1)
        rays, _ = torch.sort(torch.cat((a - .001, a, a + .001), 1), dim=1)  # [N, R]
        A, v1, v2 = rays.unsqueeze(2), span[..., 0].unsqueeze(1), span[..., 1].unsqueeze(1)
        gap = torch.abs(v2 - v1)
        crossed = (((v1 < v2) & (gap < torch.pi) & (A >= v1) & (A <= v2))
                   | ((v2 < v1) & (gap < torch.pi) & (A >= v2) & (A <= v1))
                   | ((v1 < v2) & (gap > torch.pi) & ((A >= v2) | (A <= v1)))
                   | ((v2 < v1) & (gap > torch.pi) & ((A >= v1) | (A <= v2))))  # [N, R, S]
        side = torch.argmin(torch.where(crossed, dist.unsqueeze(1), math.inf), dim=2)  # [N, R]
        keep = torch.ones_like(side, dtype=torch.bool)
        keep[:, 1:-1] = (side[:, 1:-1] != side[:, :-2]) | (side[:, 1:-1] != side[:, 2:])
        # where each ray meets its side: solve [dir, -(q1 - q0)] [t, u]^T = q0 - src per ray
        q0, q1 = end[side, 0], end[side, 1]  # [N, R, 2]
        dx, dy = torch.cos(rays), torch.sin(rays)
        m = torch.stack([dx, -(q1[..., 0] - q0[..., 0]), dy, -(q1[..., 1] - q0[..., 1])], -1).reshape(-1, 2, 2)
        b = torch.stack([q0[..., 0] - src[:, :1], q0[..., 1] - src[:, 1:]], -1).reshape(-1, 2, 1)
        t = torch.linalg.solve_ex(m, b)[0][:, 0, 0].view(n, -1)  # dropped rays may be singular: ignored below
        px, py = src[:, :1] + t * dx, src[:, 1:] + t * dy  # polygon vertices [N, R] where keep
        # crossing-number test over the kept vertices in ray order (edge from the previous kept vertex)
        idx = torch.arange(rays.shape[1], device=rays.device).expand_as(side)
        kept_idx = torch.where(keep, idx, torch.full_like(idx, -1))
        prev = torch.cat([torch.full_like(idx[:, :1], -1), kept_idx.cummax(1).values[:, :-1]], 1)
        prev = torch.where(prev >= 0, prev, kept_idx.max(1, keepdim=True).values)
        x1, y1 = px.gather(1, prev).unsqueeze(1), py.gather(1, prev).unsqueeze(1)  # [N, 1, R]
        x2, y2 = px.unsqueeze(1), py.unsqueeze(1)
        qx, qy = robot_vertices[..., 0].to(torch.float32).unsqueeze(2), robot_vertices[..., 1].to(torch.float32).unsqueeze(2)
        c1 = (y1 > qy) != (y2 > qy)
        ix = x2 + (x1 - x2) / (y1 - y2) * (qy - y2)
        inside = ((c1 & (qx < ix) & keep.unsqueeze(1)).sum(-1) % 2) == 1  # [N, V]
        return inside.any(-1)
