import torch; torch.set_num_threads(1)  # noqa: E702

import math

import pytest

from cellworld import geometry as geo
from cellworld.collisions import SCALE, SKIN
from cellworld.config import BotEvadeConfig
from cellworld.engine import DT, START_POSE, BotEvadeEngine, body_vertices

F64 = torch.float64


@pytest.fixture(scope="module")
def engines():
    """A pymunk-mode engine (N=2) and a default-mode engine (N=2) without predator logic."""
    return (BotEvadeEngine(BotEvadeConfig(collisions="pymunk"), 2),
            BotEvadeEngine(BotEvadeConfig(), 2))


def _state(eng, xy, heading, fwd, turn=0.0, key="prey"):
    """A copy of ``eng.state`` with all envs' ``key`` body at the given pose and controls."""
    s = dict(eng.state)
    n = eng.n
    s[f"{key}_xy"] = torch.tensor([list(xy)] * n, dtype=F64)
    s[f"{key}_heading"] = torch.full((n,), float(heading), dtype=F64)
    s[f"{key}_fwd"] = torch.full((n,), float(fwd), dtype=F64)
    s[f"{key}_turn"] = torch.full((n,), float(turn), dtype=F64)
    return s


def _isolated_occluder(world):
    """An occluded cell whose left neighbour is free and touches no other occluded cell."""
    occ = world.occluder_centres
    for o in occ.tolist():
        left = torch.tensor([o[0] - geo.CELL_SPACING, o[1]], dtype=F64)
        if int(((occ - left).norm(dim=-1) < 1.01 * geo.CELL_SPACING).sum()) == 1 and geo.distance_to_wall(left) > 0.05:
            return o
    raise AssertionError("no isolated occluder")


def _drive(eng, s, steps, key="prey", collider=True):
    """Drive body ``key`` for ``steps`` model steps; returns the per-step poses and body vertices."""
    active = torch.ones(eng.n, dtype=torch.bool)
    body = eng.mouse_body if key == "prey" else eng.robot_body
    poses, verts = [], []
    for _ in range(steps):
        if collider:
            eng.collider.move(s, active, DT, with_predator=key == "pred")
        else:
            eng._move(s, key, active, body)
        poses.append(s[f"{key}_xy"].clone())
        verts.append(body_vertices(s[f"{key}_xy"], s[f"{key}_heading"], body))
    return torch.stack(poses, 1), torch.stack(verts, 1)  # [N, T, 2], [N, T, V, 2]


def test_stops_at_occluder_and_default_passes_through(engines):
    eng, plain = engines
    occ = eng.occluder_centres
    o = _isolated_occluder(eng.world)
    start = (o[0] - geo.CELL_SPACING, o[1])
    face = o[0] - geo.CELL_APOTHEM  # the occluder's left (flat) edge
    s = _state(eng, start, 0.0, 0.5)
    eng.collider.sync(s)
    poses, verts = _drive(eng, s, 60)  # 0.75 units of intended travel
    assert not geo.point_in_cells(poses.reshape(-1, 2), occ).any()
    assert not geo.point_in_cells(verts.reshape(-1, 2), occ).any()
    # it stopped flush against the face (nose within 1e-3 of it), not passing and not sticking early
    nose = verts[..., 0, 0]
    assert float(nose.max()) < face
    assert float(nose[:, -1].min()) > face - 1e-3
    assert torch.allclose(poses[..., 1], torch.tensor(start[1], dtype=F64))  # a straight push does not slide
    assert torch.equal(s["prey_heading"], torch.zeros(2, dtype=F64))
    # the pymunk body mirrors the state
    x, y, _ = eng.collider.body_pose(0)
    assert (x, y) == pytest.approx(s["prey_xy"][0].tolist(), abs=1e-12)
    # default mode: the same drive goes straight through the occluded cell
    s0 = _state(plain, start, 0.0, 0.5)
    poses0, _ = _drive(plain, s0, 60, collider=False)
    assert geo.point_in_cells(poses0.reshape(-1, 2), occ).any()
    assert float(poses0[0, -1, 0]) > o[0] + geo.CELL_APOTHEM


def test_slides_along_occluder(engines):
    eng, _ = engines
    occ = eng.occluder_centres
    o = _isolated_occluder(eng.world)
    start = torch.tensor([o[0] - geo.CELL_SPACING, o[1] - 0.01], dtype=F64)
    s = _state(eng, start.tolist(), 30.0, 0.3)
    eng.collider.sync(s)
    poses, verts = _drive(eng, s, 30)
    assert not geo.point_in_cells(poses.reshape(-1, 2), occ).any()
    assert not geo.point_in_cells(verts.reshape(-1, 2), occ).any()
    # pushed into the face at 30°: deflected from the free-space line (it hit the cell) ...
    d = 0.3 * DT
    t = torch.arange(1, 31, dtype=F64).unsqueeze(-1)
    free = start + t * d * torch.tensor([math.cos(math.radians(30)), math.sin(math.radians(30))], dtype=F64)
    assert float((poses[0] - free).norm(dim=-1).max()) > 0.005
    # ... yet it never sticks: every step it keeps at least the tangential part of its motion, and gets past
    step = (poses[0, 1:] - poses[0, :-1]).norm(dim=-1)
    assert float(step.min()) > 0.45 * d
    assert float(poses[0, -1, 1]) > o[1] + geo.CELL_RADIUS


def _open_point(eng, clearance=0.1):
    """A point near the arena centre at least ``clearance`` from every occluder centre."""
    for x in torch.linspace(0.3, 0.7, 41).tolist():
        for y in torch.linspace(0.3, 0.7, 41).tolist():
            if float((torch.tensor([x, y], dtype=F64) - eng.occluder_centres).norm(dim=-1).min()) > clearance:
                return (x, y)
    raise AssertionError("no open point")


def test_free_space_motion_matches_default_bit_for_bit(engines):
    eng, plain = engines
    g = torch.Generator().manual_seed(1)
    for _ in range(20):
        xy = (0.5 + 0.2 * (torch.rand(2, generator=g) - 0.5)).tolist()
        h, fwd, turn = (360 * torch.rand(1, generator=g)).item(), (0.5 * torch.rand(1, generator=g)).item(), \
            (200 * (torch.rand(1, generator=g) - 0.5)).item()
        for key in ("prey", "pred"):
            s, s0 = _state(eng, xy, h, fwd, turn, key), _state(plain, xy, h, fwd, turn, key)
            eng.collider.move(s, torch.ones(2, dtype=torch.bool), DT, with_predator=True)
            plain._move(s0, key, torch.ones(2, dtype=torch.bool), plain.mouse_body if key == "prey" else plain.robot_body)
            near_occ = (torch.tensor(xy, dtype=F64) - eng.occluder_centres).norm(dim=-1).min() < 0.07
            if not near_occ:
                assert torch.equal(s[f"{key}_xy"], s0[f"{key}_xy"])
                assert torch.equal(s[f"{key}_heading"], s0[f"{key}_heading"])
            assert not geo.point_in_cells(s[f"{key}_xy"], eng.occluder_centres).any()


@pytest.mark.parametrize("key,heading", [("prey", 90.0), ("prey", -30.0), ("prey", 0.0), ("pred", 90.0), ("pred", 200.0)])
def test_stays_inside_arena(engines, key, heading):
    eng, _ = engines
    # start near the centre-right (free corridor towards the walls) and drive at the wall for 2 s
    starts = {90.0: (0.5, 0.85), -30.0: (0.85, 0.35), 0.0: (0.9, 0.5), 200.0: (0.12, 0.45)}
    s = _state(eng, starts[heading], heading, 0.6, key=key)
    s[f"{key}_turn"] = torch.tensor([0.0, 40.0], dtype=F64)  # env 1 also turns while pressed against the wall
    eng.collider.sync(s)
    poses, verts = _drive(eng, s, 80, key=key)
    assert geo.point_in_arena(verts.reshape(-1, 2)).all()
    assert (geo.distance_to_wall(verts.reshape(-1, 2)) > 0).all()
    assert not geo.point_in_cells(poses.reshape(-1, 2), eng.occluder_centres).any()
    # it reached the wall (within a few skins) rather than stopping early
    assert float(geo.distance_to_wall(verts[0, -1]).min()) < 1e-3


def test_mouse_and_robot_do_not_collide(engines):
    eng, plain = engines
    s = _state(eng, _open_point(eng), 0.0, 0.3)
    s["pred_xy"], s["pred_heading"] = s["prey_xy"].clone(), torch.full((2,), 180.0, dtype=F64)
    s["pred_fwd"], s["pred_turn"] = torch.full((2,), 0.1, dtype=F64), torch.zeros(2, dtype=F64)
    eng.collider.sync(s)
    s0 = dict(s)
    eng.collider.move(s, torch.ones(2, dtype=torch.bool), DT, with_predator=True)
    for key in ("prey", "pred"):
        plain._move(s0, key, torch.ones(2, dtype=torch.bool), plain.mouse_body if key == "prey" else plain.robot_body)
        assert torch.allclose(s[f"{key}_xy"], s0[f"{key}_xy"], atol=1e-12)


def test_inactive_envs_untouched(engines):
    eng, _ = engines
    o = _isolated_occluder(eng.world)
    s = _state(eng, (o[0] - geo.CELL_SPACING, o[1]), 10.0, 0.5, 30.0)
    eng.collider.sync(s)
    before = {k: v.clone() for k, v in s.items()}
    active = torch.tensor([True, False])
    for _ in range(30):
        eng.collider.move(s, active, DT, with_predator=True)
    for k in ("prey_xy", "prey_heading", "pred_xy", "pred_heading"):
        assert torch.equal(s[k][1], before[k][1])
    assert not torch.equal(s["prey_xy"][0], before["prey_xy"][0])


@pytest.fixture(scope="module")
def env():
    from cellworld.env import BotEvadeEnv
    return BotEvadeEnv(num_envs=3, collisions="pymunk")


def test_env_rollout_never_enters_occluders(env):
    from torchrl.envs.utils import check_env_specs
    eng = env.engine
    occ = eng.occluder_centres
    env.set_seed(0)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    moved = torch.zeros(3)
    for _ in range(60):
        prev = eng.state["prey_xy"].clone()
        td["action"] = torch.rand(3, 3, generator=g)
        td = env.step(td)["next"]
        s = eng.state
        moved += (s["prey_xy"] - prev).norm(dim=-1)
        for key, body in (("prey", eng.mouse_body), ("pred", eng.robot_body)):
            assert not geo.point_in_cells(s[f"{key}_xy"], occ).any()
            assert geo.point_in_arena(body_vertices(s[f"{key}_xy"], s[f"{key}_heading"], body)).all()
        assert not geo.point_in_cells(body_vertices(s["prey_xy"], s["prey_heading"], eng.mouse_body), occ).any()
        if td["done"].any():
            td = env.reset(td.select().set("_reset", td["done"]))
    assert (moved > 0.1).all()  # the bodies really moved
    check_env_specs(env)


def _assert_bodies_match_state(env, mask=None):
    col, s = env.engine.collider, env.engine.state
    for i in range(env.num_envs):
        if mask is not None and not mask[i]:
            continue
        for key in ("prey", "pred"):
            x, y, h = col.body_pose(i, key)
            assert (x, y) == pytest.approx(s[f"{key}_xy"][i].tolist(), abs=1e-12)
            hs = math.radians(float(s[f"{key}_heading"][i]))
            assert (math.cos(math.radians(h)), math.sin(math.radians(h))) == pytest.approx((math.cos(hs), math.sin(hs)))
            assert tuple(col.bodies[key][i].velocity) == (0.0, 0.0)


def test_reset_and_load_state_sync_bodies(env):
    col = env.engine.collider
    env.set_seed(3)
    td = env.reset()
    _assert_bodies_match_state(env)
    for i in range(3):
        x, y, h = col.body_pose(i, "prey")
        assert (x, y, h) == pytest.approx(START_POSE, abs=1e-12)
        assert col.bodies["prey"][i].position.x == pytest.approx(START_POSE[0] * SCALE)
    g = torch.Generator().manual_seed(1)
    for _ in range(5):
        td["action"] = torch.rand(3, 3, generator=g)
        td = env.step(td)["next"]
    sd = env.state_dict()
    _assert_bodies_match_state(env)  # bodies follow the state during stepping too
    # partial reset: only env 1 goes back to the start
    before = col.body_pose(0, "prey")
    mask = torch.tensor([False, True, False])
    env.reset(td.select().set("_reset", mask.unsqueeze(-1)))
    assert col.body_pose(1, "prey") == pytest.approx(START_POSE, abs=1e-12)
    assert col.body_pose(0, "prey") == before
    _assert_bodies_match_state(env)
    # loading a checkpoint teleports the bodies back
    env.load_state_dict(sd)
    _assert_bodies_match_state(env)
    assert col.body_pose(1, "prey")[:2] == pytest.approx(sd["sim.prey_xy"][1].tolist(), abs=1e-12)


def test_obstacle_skin_is_small():
    assert 0 < SKIN < 1e-3
