"""Optional rigid-body obstacle collisions (``collisions="pymunk"``): bodies cannot enter occluded cells or leave
the arena. An extension, not part of the original code (there bodies pass through occluded cells and only the
arena wall check of :meth:`BotEvadeEngine._move` applies); the default ``collisions="none"`` never imports this.

How it works
------------
Every env owns one :class:`pymunk.Space` (no gravity) holding

* static shapes: one hexagon :class:`pymunk.Poly` per occluded cell (pointy-top, circumradius ``CELL_RADIUS``) and
  six thick :class:`pymunk.Segment` capsules just outside the arena edges whose inner faces are the arena wall;
* two dynamic bodies (mass 1, infinite moment: pymunk never changes their orientation) with the mouse and robot
  body polygons. A :class:`pymunk.ShapeFilter` puts them in categories that only collide with the obstacles, so the
  mouse and the robot never collide with each other.

All shapes have zero friction and zero elasticity. Pymunk works in scaled units (``SCALE`` = 1000 per arena unit,
so chipmunk's absolute tolerances are negligible) and the obstacle shapes carry a ``SKIN`` (rounded-corner radius)
of 2e-4 arena units, so a resolved body keeps that tiny gap to the true hexagons and wall.

A model step of ``dt`` resolves the intended motion "turn by ``turn·dt``, then advance ``fwd·dt`` along the new
heading" with pymunk's contact manifolds (``Space.shape_query``, GJK/EPA penetration depth and normal) as
position-based rigid contacts: the rotation and then the translation are cut into pieces of at most ``MAX_STEP``
(2.5e-3 arena units, half the mouse's thickness, so nothing can tunnel) of vertex travel; after each piece every
penetration is removed by moving the body along the contact normal (deepest contact first). Removing only the
normal component is exactly a frictionless, inelastic contact: the body slides along obstacles and stops when it
pushes straight into them. A piece that cannot be resolved (a body wedged between two obstacles) is undone and
the rest of that phase dropped, so the reported heading is then the heading actually reached. (Chipmunk's impulse
solver, ``Space.step``, integrates positions before it solves contacts and pushes penetrations out only over the
following steps, which would leave overlaps at model-step ends; the projection above has none.)

Exactness and speed: envs whose body cannot reach any obstacle during the step (centre farther than body radius +
travel from every occluder and from the wall) skip pymunk, and so does any body whose pieces met no contact; both
use the same tensor formula as the default mode, so in free space this mode moves the bodies bit for bit like the
original. Only bodies near obstacles go through pymunk, in a Python loop over envs (and ``compile=True`` is not
available): this mode is slow and meant for studies, not throughput. On a busy 2-core CPU it measured N=1: 20
env steps/s (default mode 23), N=8: 23 batched steps/s = 185 env steps/s (default 28 = 226); the pymunk part
grows linearly with N.

Known pymunk quirk handled here: for segment-versus-polygon queries chipmunk's ``cpShapesCollide`` returns
``ContactPoint.distance`` with the wrong sign (it swaps the shapes internally), so the penetration depth is
computed from the contact points and the normal instead.
"""
from __future__ import annotations

import math

import pymunk
import torch

from . import geometry as geo

#: pymunk units per arena unit
SCALE = 1000.0
#: rounded-corner radius of the obstacle shapes (arena units): the gap a resolved body keeps to the true obstacles
SKIN = 2e-4
#: largest travel of any body vertex per resolution piece (arena units); below half the mouse thickness (0.005)
MAX_STEP = 2.5e-3
#: most pieces per phase (rotation, translation) of one model step
MAX_PIECES = 64
#: push-out iterations per piece
MAX_ITER = 8
#: penetration depth (pymunk units) treated as resolved, and the extra clearance of each push-out
_TOL = 1e-5
_EPS = 1e-4
#: capsule radius of the wall segments (arena units)
_WALL_RADIUS = 0.1

WALL, OCCLUDER, MOUSE, ROBOT = 1, 2, 4, 8
_OBSTACLE_FILTER = pymunk.ShapeFilter(categories=WALL | OCCLUDER, mask=MOUSE | ROBOT)
_MOUSE_FILTER = pymunk.ShapeFilter(categories=MOUSE, mask=WALL | OCCLUDER)
_ROBOT_FILTER = pymunk.ShapeFilter(categories=ROBOT, mask=WALL | OCCLUDER)
_DEG = math.pi / 180.0


class PymunkCollider:
    """Per-env pymunk spaces for ``collisions="pymunk"`` (see the module docstring).

    Args:
        world: the :class:`~cellworld.world.World` (its ``occluder_centres`` become static hexagons).
        num_envs: number of envs N (one space each).
        mouse_body, robot_body: [V, 2] body polygons in the body frame (heading along +x), arena units.

    Attributes:
        spaces: the N :class:`pymunk.Space` objects.
        bodies: ``{"prey": [N bodies], "pred": [N bodies]}``; ``shapes`` likewise. The bodies mirror the engine
            state (position × ``SCALE``, angle = radians(heading)) after every :meth:`move` and :meth:`sync`.
    """

    def __init__(self, world, num_envs: int, mouse_body: torch.Tensor, robot_body: torch.Tensor):
        self.n = int(num_envs)
        self.occluder_centres = world.occluder_centres.detach().to("cpu", torch.float64)
        self.body_shapes = {"prey": mouse_body.detach().to("cpu", torch.float64),
                            "pred": robot_body.detach().to("cpu", torch.float64)}
        #: farthest body vertex from the body centre (arena units)
        self.reach = {k: float(v.norm(dim=-1).max()) for k, v in self.body_shapes.items()}
        self.spaces: list[pymunk.Space] = []
        self.bodies = {"prey": [], "pred": []}
        self.shapes = {"prey": [], "pred": []}
        hexes = geo.hexagon_vertices(self.occluder_centres).mul(SCALE).tolist()  # [O, 6, 2]
        arena = geo.arena_vertices().tolist()
        walls = []
        for i in range(6):
            (ax, ay), (bx, by) = arena[i], arena[(i + 1) % 6]
            a = math.radians(30.0 + 60.0 * i)  # outward normal of the edge between the vertices at 60°i, 60°(i+1)
            ox, oy = _WALL_RADIUS * math.cos(a), _WALL_RADIUS * math.sin(a)
            walls.append(((SCALE * (ax + ox), SCALE * (ay + oy)), (SCALE * (bx + ox), SCALE * (by + oy))))
        for _ in range(self.n):
            space = pymunk.Space()
            space.gravity = (0.0, 0.0)
            static = []
            for a, b in walls:
                static.append(pymunk.Segment(space.static_body, a, b, SCALE * (_WALL_RADIUS + SKIN)))
            for verts in hexes:
                static.append(pymunk.Poly(space.static_body, verts, radius=SCALE * SKIN))
            for shape in static:
                shape.friction, shape.elasticity = 0.0, 0.0
                shape.filter = _OBSTACLE_FILTER
                shape.collision_type = WALL if isinstance(shape, pymunk.Segment) else OCCLUDER
            space.add(*static)
            for key, filt in (("prey", _MOUSE_FILTER), ("pred", _ROBOT_FILTER)):
                body = pymunk.Body(1.0, float("inf"))
                shape = pymunk.Poly(body, (self.body_shapes[key] * SCALE).tolist())
                shape.friction, shape.elasticity, shape.filter = 0.0, 0.0, filt
                shape.collision_type = MOUSE if key == "prey" else ROBOT
                space.add(body, shape)
                self.bodies[key].append(body)
                self.shapes[key].append(shape)
            self.spaces.append(space)

    # ------------------------------------------------------------------ public API
    def sync(self, s: dict, mask: torch.Tensor | None = None) -> None:
        """Teleport the bodies of envs ``mask`` [N] bool (all when None) to the poses in state ``s``, velocities 0."""
        idx = list(range(self.n)) if mask is None else torch.nonzero(mask.cpu()).squeeze(-1).tolist()
        if not idx:
            return
        for key in ("prey", "pred"):
            xy = s[f"{key}_xy"].detach().cpu()[idx].tolist()
            h = s[f"{key}_heading"].detach().cpu()[idx].tolist()
            bodies = self.bodies[key]
            for i, (x, y), hd in zip(idx, xy, h):
                body = bodies[i]
                body.position = (x * SCALE, y * SCALE)
                body.angle = hd * _DEG
                body.velocity = (0.0, 0.0)
                body.angular_velocity = 0.0

    def move(self, s: dict, active: torch.Tensor, dt: float, with_predator: bool) -> None:
        """One model step of motion for the envs in ``active`` [N] bool: replaces ``s["prey_xy"]``,
        ``s["prey_heading"]`` (and the ``pred_`` ones when ``with_predator``) with resolved poses."""
        for key in ("prey", "pred") if with_predator else ("prey",):
            self._move_body(s, key, active, dt)

    def body_pose(self, env: int, key: str = "prey") -> tuple[float, float, float]:
        """(x, y, heading in degrees wrapped to (-180, 180]) of a pymunk body, in arena units."""
        body = self.bodies[key][env]
        a = math.degrees(body.angle)
        return body.position.x / SCALE, body.position.y / SCALE, math.remainder(a, 360.0)

    def penetration(self, env: int, key: str = "prey") -> float:
        """Deepest overlap (arena units) of a body with the (skin-inflated) obstacles at its current pymunk pose."""
        return self._depth(self.spaces[env], self.shapes[key][env])[0] / SCALE

    # ------------------------------------------------------------------ internals
    def _move_body(self, s: dict, key: str, active: torch.Tensor, dt: float) -> None:
        xy, h = s[f"{key}_xy"], s[f"{key}_heading"]
        dist = s[f"{key}_fwd"] * dt
        new_h = h + s[f"{key}_turn"] * dt
        a_new = new_h * _DEG
        # the default mode's free-space move (same formula as BotEvadeEngine._move, bit for bit)
        full = xy + dist.unsqueeze(-1) * torch.stack([torch.cos(a_new), torch.sin(a_new)], -1)
        # bodies that cannot reach an obstacle this step (centre farther than reach + travel) skip pymunk
        travel = dist.abs() + (self.reach[key] + SKIN + 1e-6)
        clear = geo.distance_to_wall(xy) > travel
        if self.occluder_centres.numel():
            occ = self.occluder_centres.to(xy.device, xy.dtype)
            d2 = (xy.unsqueeze(1) - occ).square().sum(-1).amin(-1)
            clear &= d2 > (travel + geo.CELL_RADIUS).square()
        near = active & ~clear
        rows = torch.cat([xy, h.unsqueeze(-1), dist.unsqueeze(-1), new_h.unsqueeze(-1), full,
                          active.unsqueeze(-1).to(xy.dtype), near.unsqueeze(-1).to(xy.dtype)], -1).detach().cpu().tolist()
        bodies = self.bodies[key]
        fix_i, fix_xy, fix_h = [], [], []
        for i, (x, y, h0, d, h1, fx, fy, on, close) in enumerate(rows):
            if not on:
                continue
            if close:
                res = self._resolve(i, key, x, y, h0, d, h1)
                if res is not None:
                    fix_i.append(i)
                    fix_xy.append(res[:2])
                    fix_h.append(h1 if res[2] is None else res[2])
                    continue
            body = bodies[i]  # mirror the free-space pose into the pymunk body
            body.position = (fx * SCALE, fy * SCALE)
            body.angle = h1 * _DEG
        out_xy, out_h = full, new_h
        if fix_i:
            ii = torch.tensor(fix_i, device=xy.device)
            out_xy, out_h = full.clone(), new_h.clone()
            out_xy[ii] = torch.tensor(fix_xy, dtype=xy.dtype, device=xy.device)
            out_h[ii] = torch.tensor(fix_h, dtype=h.dtype, device=h.device)
        s[f"{key}_xy"] = torch.where(active.unsqueeze(-1), out_xy, xy)
        s[f"{key}_heading"] = torch.where(active, out_h, h)

    def _resolve(self, i: int, key: str, x: float, y: float, h0: float, d: float, h1: float):
        """Resolve one body's model step in pymunk. Returns None if no contact changed the free-space motion,
        else (x, y, heading or None) in arena units / degrees (heading None: the full rotation was reached)."""
        space, shape, body = self.spaces[i], self.shapes[key][i], self.bodies[key][i]
        reach = self.reach[key]
        body.position = (x * SCALE, y * SCALE)
        body.angle = h0 * _DEG
        body.velocity = (0.0, 0.0)
        depth, touched = self._push_out(space, shape, body)  # an initial overlap (e.g. a spawn pose) is resolved
        heading = h1
        turn = h1 - h0
        n_rot = min(MAX_PIECES, math.ceil(abs(turn) * _DEG * reach / MAX_STEP))
        for k in range(1, n_rot + 1):
            pos = body.position
            hk = h1 if k == n_rot else h0 + turn * k / n_rot
            body.angle = hk * _DEG
            d_new, moved = self._push_out(space, shape, body)
            touched |= moved
            if d_new > _TOL and d_new > depth + _TOL:  # wedged: undo this piece and stop turning
                body.position = pos
                heading = h0 + turn * (k - 1) / n_rot
                body.angle = heading * _DEG
                touched = True
                break
            depth = d_new
        n_lin = min(MAX_PIECES, math.ceil(abs(d) / MAX_STEP))
        if n_lin:
            a = heading * _DEG
            sx, sy = SCALE * d / n_lin * math.cos(a), SCALE * d / n_lin * math.sin(a)
            for _ in range(n_lin):
                pos = body.position
                body.position = (pos.x + sx, pos.y + sy)
                d_new, moved = self._push_out(space, shape, body)
                touched |= moved
                if d_new > _TOL and d_new > depth + _TOL:  # wedged: undo this piece and stop
                    body.position = pos
                    touched = True
                    break
                depth = d_new
        if not touched and heading == h1:
            return None
        p = body.position
        return p.x / SCALE, p.y / SCALE, (None if heading == h1 else heading)

    @staticmethod
    def _depth(space, shape):
        """(deepest penetration, its normal) of ``shape`` against the obstacles, pymunk units; normal a -> b."""
        best, normal = 0.0, None
        for info in space.shape_query(shape):
            cps = info.contact_point_set
            n = cps.normal
            for p in cps.points:
                # depth from the contact points: chipmunk's cpShapesCollide flips the sign of ``distance`` when it
                # swaps the shape order internally (segment-vs-poly queries), the points and normal stay right
                depth = (p.point_a.x - p.point_b.x) * n.x + (p.point_a.y - p.point_b.y) * n.y
                if depth > best:
                    best, normal = depth, n
        return best, normal

    def _push_out(self, space, shape, body):
        """Remove penetrations deepest first by moving the body along the contact normal (frictionless contact).
        Returns (remaining depth, whether the body was moved)."""
        moved = False
        for _ in range(MAX_ITER):
            depth, normal = self._depth(space, shape)
            if depth <= _TOL:
                return depth, moved
            p = body.position
            body.position = (p.x - normal.x * (depth + _EPS), p.y - normal.y * (depth + _EPS))
            moved = True
        return self._depth(space, shape)[0], moved
