"""Property tests of the vectorised arena geometry (cellworld.geometry) against brute-force references."""
import math

import numpy as np
import pytest
import torch
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from cellworld import geometry as geo
from cellworld.world import World

torch.set_num_threads(1)

R = geo.CELL_RADIUS
SQRT3 = math.sqrt(3)
F64 = torch.float64
FAST = settings(max_examples=100, deadline=None)
SLOW = settings(max_examples=50, deadline=None)


class _World:
    """World 21_05, loaded on first use (a plain object rather than a fixture keeps hypothesis reports short)."""

    def __getattr__(self, name):
        return getattr(World.load("21_05"), name)

    def __repr__(self):
        return "World('21_05')"


world = _World()


def t(*xy):
    return torch.tensor(xy, dtype=F64)


coord = st.floats(-0.05, 1.05, allow_nan=False)
unit = st.floats(0.0, 1.0, allow_nan=False)
angle = st.floats(0.0, 2 * math.pi, allow_nan=False)


@st.composite
def arena_points(draw, margin=0.0):
    """Points in the arena (or on its wall) shrunk by ``margin``: drawn in polar form over the arena hexagon."""
    theta = draw(angle)
    # distance from the centre to the (shrunk) wall along direction theta; wall normals at 30° + k·60°
    a = theta % (math.pi / 3) - math.pi / 6
    reach = (geo.ARENA_APOTHEM - margin) / math.cos(a)
    r = draw(unit) * reach
    return (0.5 + r * math.cos(theta), 0.5 + r * math.sin(theta))


# ---------------------------------------------------------------- brute-force references (plain python floats)

def ref_point_in_hexagon(x, y, cx, cy, radius):
    """Closed pointy-top hexagon (vertices at 30° + k·60°) as the intersection of its 3 slabs."""
    ap = radius * SQRT3 / 2
    dx, dy = x - cx, y - cy
    return all(abs(dx * math.cos(a) + dy * math.sin(a)) <= ap for a in (0.0, math.pi / 3, 2 * math.pi / 3))


def ref_hexagon_vertices(cx, cy, radius):
    return [(cx + radius * math.cos(math.radians(30 + 60 * k)), cy + radius * math.sin(math.radians(30 + 60 * k)))
            for k in range(6)]


def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def ref_segments_intersect(p, q, a, b):
    d1 = _orient(*a, *b, *p)
    d2 = _orient(*a, *b, *q)
    d3 = _orient(*p, *q, *a)
    d4 = _orient(*p, *q, *b)
    return ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 * d2 < 0 and d3 * d4 < 0


def ref_segment_hits_hexagon(p, q, c, radius, samples=2001):
    """Dense sampling of the segment with point-in-hexagon, plus exact edge crossings."""
    for k in range(samples):
        s = k / (samples - 1)
        if ref_point_in_hexagon(p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]), *c, radius):
            return True
    verts = ref_hexagon_vertices(*c, radius)
    return any(ref_segments_intersect(p, q, verts[k], verts[(k + 1) % 6]) for k in range(6))


# ---------------------------------------------------------------- line of sight

@FAST
@given(arena_points(), arena_points())
def test_line_of_sight_symmetric(p, q):
    p, q = t(*p), t(*q)
    occ = world.occluder_centres
    assert bool(geo.line_of_sight(p, q, occ)) == bool(geo.line_of_sight(q, p, occ))


def test_line_of_sight_symmetric_bulk():
    g = torch.Generator().manual_seed(0)
    p = torch.rand(20000, 2, generator=g, dtype=F64)
    q = torch.rand(20000, 2, generator=g, dtype=F64)
    keep = geo.point_in_arena(p) & geo.point_in_arena(q)
    p, q = p[keep], q[keep]
    los = geo.line_of_sight(p, q, world.occluder_centres)
    assert torch.equal(los, geo.line_of_sight(q, p, world.occluder_centres))
    assert 0.1 < los.double().mean() < 0.9  # the sample exercises both outcomes


def test_line_of_sight_between_all_cell_centres_symmetric():
    c = world.centres
    los = geo.line_of_sight(c.unsqueeze(1), c.unsqueeze(0), world.occluder_centres)
    assert torch.equal(los, los.T)


@FAST
@given(st.integers(0, 35), angle, st.floats(0.0, 0.05), st.floats(0.0, 0.05))
def test_segment_through_occluded_centre_blocked(k, theta, a, b):
    c = world.occluder_centres[k]
    d = t(math.cos(theta), math.sin(theta))
    assume(a + b > 0)
    p, q = c - a * d, c + b * d
    assert not bool(geo.line_of_sight(p, q, world.occluder_centres))
    assert not bool(geo.line_of_sight(q, p, world.occluder_centres))


def test_segment_between_neighbouring_free_centres_clear():
    from cellworld.world import CONNECTION_PATTERN
    index = {tuple(c): i for i, c in enumerate(world.coords.tolist())}
    pairs = [(i, index[(cx + dx, cy + dy)]) for i, (cx, cy) in enumerate(world.coords.tolist())
             for dx, dy in CONNECTION_PATTERN if (cx + dx, cy + dy) in index]
    pairs = torch.tensor([(i, j) for i, j in pairs if not world.occluded[i] and not world.occluded[j]])
    assert len(pairs) > 700
    los = geo.line_of_sight(world.centres[pairs[:, 0]], world.centres[pairs[:, 1]], world.occluder_centres)
    assert bool(los.all())


@FAST
@given(st.integers(0, 35), st.integers(0, 5), st.floats(-0.5, 0.5), st.floats(0.0, 0.1), st.floats(0.0, 0.1))
def test_touching_a_vertex_blocks(k, v, tilt, a, b):
    """A segment that only touches an occluder's vertex (tangent through it, or ending on it) is blocked; moved
    1e-9 away from the hexagon it is clear."""
    occ = world.occluder_centres
    c = occ[k]
    vert = geo.hexagon_vertices(c)[v]
    radial = (vert - c) / R
    tangent = t(-float(radial[1]), float(radial[0]))
    # any direction within ±30° (less a little) of the tangent stays outside the hexagon's 120° corner
    d = math.cos(tilt) * tangent + math.sin(tilt) * radial
    assume(a + b > 1e-6)
    p, q = vert - a * d, vert + b * d
    assert bool(geo.segments_hit_cells(p, q, c))
    assert bool(geo.segments_hit_cells(q, p, c))
    assert not bool(geo.line_of_sight(p, q, occ))
    # ... and moving it outwards by 1e-9 clears this hexagon
    off = 1e-9 * radial
    assert not bool(geo.segments_hit_cells(p + off, q + off, c))


def test_touching_exact_cases():
    """Exactly representable touching configurations around a hexagon at the origin."""
    z = t(0.0, 0.0)
    assert bool(geo.segments_hit_cells(t(-0.01, R), t(0.01, R), z))       # tangent at the top vertex
    assert bool(geo.segments_hit_cells(t(0.0, R), t(0.0, 1.0), z))        # ends on the top vertex
    assert bool(geo.segments_hit_cells(t(0.0, -1.0), t(0.0, -R), z))      # ends on the bottom vertex
    assert bool(geo.segments_hit_cells(t(geo.CELL_APOTHEM, -0.2), t(geo.CELL_APOTHEM, 0.2), z))  # along an edge
    assert not bool(geo.segments_hit_cells(t(-0.01, R + 1e-9), t(0.01, R + 1e-9), z))
    verts = geo.hexagon_vertices(z)
    assert bool(geo.point_in_cells(verts, z.unsqueeze(0)).all())          # closed hexagons contain their vertices
    assert bool(geo.segments_hit_cells(verts, 3 * verts, z).all())        # radial rays leaving a vertex


# ---------------------------------------------------------------- segments_hit_cells vs brute force

@st.composite
def segments_near_a_cell(draw):
    cx, cy = draw(st.floats(0.1, 0.9)), draw(st.floats(0.1, 0.9))
    px = cx + draw(st.floats(-3 * R, 3 * R))
    py = cy + draw(st.floats(-3 * R, 3 * R))
    theta, length = draw(angle), draw(st.floats(0.0, 6 * R))
    return (px, py), (px + length * math.cos(theta), py + length * math.sin(theta)), (cx, cy)


@SLOW
@given(segments_near_a_cell())
def test_segments_hit_cells_matches_brute_force(case):
    p, q, c = case
    # unambiguous cases only: the answer is the same for a hexagon 1e-6 smaller and 1e-6 larger
    inner = ref_segment_hits_hexagon(p, q, c, R * (1 - 1e-6))
    outer = ref_segment_hits_hexagon(p, q, c, R * (1 + 1e-6))
    assume(inner == outer)
    assert bool(geo.segments_hit_cells(t(*p), t(*q), t(*c))) == inner
    assert bool(geo.segments_hit_cells(t(*q), t(*p), t(*c))) == inner


def test_segments_hit_cells_matches_brute_force_bulk():
    """Many random segments near a hexagon at the origin, vectorised numpy reference (sampling + edge crossings)."""
    rng = np.random.default_rng(1)
    n = 4000
    p = rng.uniform(-3 * R, 3 * R, (n, 2))
    theta = rng.uniform(0, 2 * np.pi, n)
    q = p + rng.uniform(0, 6 * R, (n, 1)) * np.stack([np.cos(theta), np.sin(theta)], -1)

    def ref(radius):
        s = np.linspace(0, 1, 801)
        pts = p[:, None] + s[None, :, None] * (q - p)[:, None]
        inside = np.ones(pts.shape[:2], dtype=bool)
        for a in (0.0, np.pi / 3, 2 * np.pi / 3):
            inside &= np.abs(pts[..., 0] * np.cos(a) + pts[..., 1] * np.sin(a)) <= radius * SQRT3 / 2
        hit = inside.any(1)
        ang = np.radians(30 + 60 * np.arange(7))
        vx, vy = radius * np.cos(ang), radius * np.sin(ang)
        for k in range(6):
            a, b = np.array([vx[k], vy[k]]), np.array([vx[k + 1], vy[k + 1]])
            o = lambda u, v, w: (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])
            d1, d2 = o(a, b, p), o(a, b, q)
            d3, d4 = o(p, q, a), o(p, q, b)
            hit |= (d1 * d2 < 0) & (d3 * d4 < 0)
        return hit

    inner, outer = ref(R * (1 - 1e-6)), ref(R * (1 + 1e-6))
    sure = inner == outer
    assert sure.mean() > 0.99 and 0.1 < inner[sure].mean() < 0.9
    got = geo.segments_hit_cells(torch.from_numpy(p), torch.from_numpy(q), torch.zeros(2, dtype=F64)).numpy()
    assert np.array_equal(got[sure], inner[sure])
    # broadcasting: [n, 1, 2] segments against [1, K, 2] centres == per-centre loop
    centres = torch.tensor([[0.0, 0.0], [0.02, -0.03], [-0.05, 0.01]], dtype=F64)
    pt, qt = torch.from_numpy(p), torch.from_numpy(q)
    many = geo.segments_hit_cells(pt.unsqueeze(1), qt.unsqueeze(1), centres.unsqueeze(0))
    assert many.shape == (n, 3)
    for k in range(3):
        assert torch.equal(many[:, k], geo.segments_hit_cells(pt, qt, centres[k]))


# ---------------------------------------------------------------- arena

def test_arena_vertices_and_centre_inside():
    v = geo.arena_vertices()
    assert torch.allclose((v - 0.5).norm(dim=-1), torch.full((6,), 0.5, dtype=F64), atol=1e-15)
    assert torch.allclose(v[0], t(1.0, 0.5)) and torch.allclose(v[1], t(0.75, 0.5 + SQRT3 / 4))
    # the computed vertices are on the wall up to rounding (some are ~1e-16 outside)
    assert bool(geo.point_in_arena(v, margin=-1e-12).all())
    assert geo.distance_to_wall(v).abs().max() < 1e-12
    assert bool(geo.point_in_arena(t(1.0, 0.5))) and bool(geo.point_in_arena(t(0.0, 0.5)))
    assert bool(geo.point_in_arena(t(0.5, 0.5)))
    assert geo.distance_to_wall(t(0.5, 0.5)).item() == pytest.approx(SQRT3 / 4, abs=1e-15)
    assert geo.ARENA_APOTHEM == pytest.approx(SQRT3 / 4, abs=1e-15)


@FAST
@given(st.integers(0, 5), unit)
def test_wall_points_and_just_outside(k, s):
    v = geo.arena_vertices()
    a, b = v[k], v[(k + 1) % 6]
    w = a + s * (b - a)
    mid = (a + b) / 2
    normal = (mid - 0.5) / (mid - 0.5).norm()
    assert abs(geo.distance_to_wall(w).item()) < 1e-12
    assert not bool(geo.point_in_arena(w + 1e-9 * normal))
    assert geo.distance_to_wall(w + 1e-9 * normal).item() < 0
    assert bool(geo.point_in_arena(w - 1e-9 * normal))


@FAST
@given(arena_points(margin=1e-9))
def test_distance_to_wall_positive_inside(p):
    d = geo.distance_to_wall(t(*p)).item()
    assert 0 < d <= SQRT3 / 4 + 1e-15
    assert bool(geo.point_in_arena(t(*p)))


@FAST
@given(coord, coord, coord, coord)
def test_distance_to_wall_one_lipschitz(ax, ay, bx, by):
    a, b = t(ax, ay), t(bx, by)
    da, db = geo.distance_to_wall(a).item(), geo.distance_to_wall(b).item()
    assert abs(da - db) <= (a - b).norm().item() + 1e-12


@FAST
@given(arena_points())
def test_distance_to_wall_is_euclidean_inside(p):
    """Inside the arena the value is the true distance to the nearest wall segment."""
    v = geo.arena_vertices()
    d = geo.point_segment_distance(t(*p).expand(6, 2), v, v.roll(-1, 0)).min().item()
    assert geo.distance_to_wall(t(*p)).item() == pytest.approx(d, abs=1e-12)


# ---------------------------------------------------------------- nearest centre and snapping

def _voronoi_margin(xy, centres):
    """Distance from xy to the boundary of its nearest centre's Voronoi cell (brute force)."""
    d2 = ((centres - xy) ** 2).sum(-1)
    i = int(d2.argmin())
    others = torch.arange(len(centres)) != i
    gap = (d2[others] - d2[i]) / (2 * (centres[others] - centres[i]).norm(dim=-1))
    return i, gap.min().item()


@FAST
@given(coord, coord)
def test_nearest_centre_brute_force(x, y):
    xy = t(x, y)
    got = int(geo.nearest_centre(xy, world.centres))
    d = [math.hypot(x - cx, y - cy) for cx, cy in world.centres.tolist()]
    assert d[got] == pytest.approx(min(d), abs=1e-15)
    best = min(range(len(d)), key=lambda i: d[i])
    if sorted(d)[1] - sorted(d)[0] > 1e-12:
        assert got == best


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("free_only", [False, True])
def test_centre_grid_equals_the_brute_force(dtype, free_only):
    """The bucket search returns the brute force's index for every point: random ones in and around the arena,
    exact ties (midpoints of two centres, the centres themselves), points far outside and NaN."""
    w = World.load()
    centres = (w.centres[w.free_ids] if free_only else w.centres).to(dtype)
    g = torch.Generator().manual_seed(0)
    i, j = torch.randint(len(centres), (2, 20000), generator=g)
    xy = torch.cat([torch.rand(50000, 2, generator=g, dtype=dtype) * 1.4 - 0.2, (centres[i] + centres[j]) / 2,
                    centres, torch.tensor([[math.nan, 0.5], [5.0, -3.0], [math.inf, 0.5]], dtype=dtype)])
    grid = geo.CentreGrid(centres)
    assert grid.table.shape[-1] < len(centres) / 10            # it does prune
    assert torch.equal(grid(xy), geo.nearest_centre(xy, centres))
    assert grid(xy.view(-1, 1, 2)).shape == (len(xy), 1)


@FAST
@given(coord, coord)
def test_centre_grid_on_any_point(x, y):
    assert int(geo.CentreGrid(world.centres)(t(x, y))) == int(geo.nearest_centre(t(x, y), world.centres))


def test_nearest_centre_ties_to_lowest_index():
    centres = t([0.0, 0.0], [1.0, 0.0], [0.0, 0.0])
    assert int(geo.nearest_centre(t(0.5, 0.0), centres)) == 0
    assert geo.nearest_centre(torch.zeros(4, 3, 2, dtype=F64), centres).shape == (4, 3)


@FAST
@given(arena_points())
def test_snap_exact_nearest_free(p):
    xy = t(*p)
    cell = int(world.snap(xy, exact=True))
    assert not bool(world.occluded[cell])
    free = world.centres[world.free_ids]
    d = (free - xy).norm(dim=-1)
    assert (world.centres[cell] - xy).norm().item() == pytest.approx(d.min().item(), abs=1e-15)


@FAST
@given(arena_points())
def test_snap_lookup_agrees_with_exact_away_from_voronoi_boundaries(p):
    xy = t(*p)
    free = world.centres[world.free_ids]
    i, margin = _voronoi_margin(xy, free)
    assume(margin > 0.002)
    assert int(world.snap(xy)) == int(world.free_ids[i]) == int(world.snap(xy, exact=True))


def test_snap_lookup_agrees_with_exact_bulk():
    g = torch.Generator().manual_seed(2)
    xy = torch.rand(20000, 2, generator=g, dtype=F64)
    xy = xy[geo.point_in_arena(xy)]
    free = world.centres[world.free_ids]
    d2 = ((xy.unsqueeze(1) - free) ** 2).sum(-1)
    two = d2.topk(2, largest=False)
    # distance to the bisector with the second nearest is an upper bound of the Voronoi margin; use the exact one
    i = two.indices[:, 0]
    gap = (d2 - two.values[:, :1]) / (2 * (free.unsqueeze(0) - free[i].unsqueeze(1)).norm(dim=-1)).clamp_min(1e-30)
    gap[torch.arange(len(xy)), i] = math.inf
    far = gap.min(1).values > 0.002
    assert far.double().mean() > 0.8
    exact = world.snap(xy, exact=True)
    assert torch.equal(exact, world.free_ids[i])
    assert torch.equal(world.snap(xy)[far], exact[far])
    # batch shapes are preserved
    assert world.snap(xy[:12].view(3, 4, 2)).shape == (3, 4)


# ---------------------------------------------------------------- cells

def test_hexagon_vertices_on_circumcircle():
    v = geo.hexagon_vertices(world.centres)
    assert v.shape == (331, 6, 2)
    dist = (v - world.centres.unsqueeze(1)).norm(dim=-1)
    assert torch.allclose(dist, torch.full_like(dist, R), atol=1e-15, rtol=0)
    rel = v[0] - world.centres[0]
    ang = torch.rad2deg(torch.atan2(rel[:, 1], rel[:, 0]))
    assert torch.allclose(geo.wrap_degrees(ang - 30 - 60 * torch.arange(6, dtype=F64)), torch.zeros(6, dtype=F64),
                          atol=1e-9)
    assert 2 * R == pytest.approx(0.05412658773652734, abs=1e-15)  # the original cell_transformation size
    assert geo.CELL_APOTHEM == pytest.approx(R * SQRT3 / 2, abs=1e-17)


def test_neighbouring_cells_share_an_edge():
    """Centre spacing of neighbours is the flat-to-flat width: hexagons meet along an edge without overlap."""
    c = world.centres
    d = (c.unsqueeze(0) - c.unsqueeze(1)).norm(dim=-1)
    d = d + torch.eye(331, dtype=F64)
    assert d.min().item() == pytest.approx(geo.CELL_SPACING, abs=1e-12)


@FAST
@given(arena_points(margin=0.05))
def test_cells_tile_the_arena(p):
    xy = t(*p)
    assert geo.distance_to_wall(xy).item() >= 0.05 - 1e-12
    i = int(geo.nearest_centre(xy, world.centres))
    assert bool(geo.point_in_cells(xy, world.centres[i].unsqueeze(0)))
    assert ref_point_in_hexagon(*p, *world.centres[i].tolist(), R * (1 + 1e-9))


def test_cells_tile_the_arena_bulk():
    g = torch.Generator().manual_seed(3)
    xy = torch.rand(20000, 2, generator=g, dtype=F64)
    xy = xy[geo.distance_to_wall(xy) > 0.05]
    i = geo.nearest_centre(xy, world.centres)
    assert bool(geo.segments_hit_cells(xy, xy, world.centres[i]).all())
    # and (away from cell boundaries) in no other cell
    inside_all = geo.segments_hit_cells(xy.unsqueeze(1), xy.unsqueeze(1), world.centres.unsqueeze(0))
    assert (inside_all.sum(1) == 1).double().mean() > 0.999


# ---------------------------------------------------------------- angles

@FAST
@given(st.floats(-1e6, 1e6, allow_nan=False), st.sampled_from([torch.float64, torch.float32]))
@example(-180.00000000000003, torch.float64)
@example(-180.00001, torch.float32)
@example(-180.0, torch.float64)
@example(180.0, torch.float64)
@example(540.0, torch.float32)
def test_wrap_degrees_range(a, dtype):
    x = torch.tensor(a, dtype=dtype)
    w = geo.wrap_degrees(x)
    assert w.dtype == dtype
    assert -180.0 <= w.item() < 180.0
    turns = (x.double() - w.double()).item() / 360.0
    assert abs(turns - round(turns)) < 1e-6 * max(1.0, abs(a) / 360)


def test_wrap_degrees_values():
    x = t(-540.0, -180.0, -179.5, 0.0, 179.5, 180.0, 359.0, 720.0)
    assert geo.wrap_degrees(x).tolist() == [-180.0, -180.0, -179.5, 0.0, 179.5, -180.0, -1.0, 0.0]
