import torch; torch.set_num_threads(1)  # noqa: E702

import math

import numpy as np
import pytest
from PIL import Image

from cellworld import geometry as geo
from cellworld.render import ARENA, OCCLUSION, frame_height, render_frame, to_pixels, write_video
from cellworld.world import World

WIDTH = 400


@pytest.fixture(scope="module")
def world():
    return World.load("21_05")


def pixel(frame, xy, width=WIDTH):
    px, py = to_pixels(np.asarray(xy, dtype=np.float64), width)
    return frame[int(py), int(px)].astype(int)


def free_point(world, centre, radius, margin=0.015):
    """A point at ``radius`` from ``centre`` clear of every occluder by ``margin`` (arena units)."""
    occ = world.occluder_centres
    for k in range(72):
        a = 2 * math.pi * k / 72
        xy = (centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a))
        t = torch.tensor(xy, dtype=torch.float64)
        if (t - occ).norm(dim=-1).min() > geo.CELL_RADIUS + margin and geo.distance_to_wall(t) > margin:
            return xy
    raise AssertionError("no free point found")


def test_shape_dtype_and_height(world):
    f = render_frame(world, (0.1, 0.5), 0.0)
    assert f.shape == (692, 800, 3) and f.dtype == np.uint8
    f = render_frame(world, (0.1, 0.5), 0.0, width=WIDTH)
    assert f.shape == (frame_height(WIDTH), WIDTH, 3) and f.dtype == np.uint8
    assert frame_height(800) == 692  # the original window is 800 x 692


def test_background_arena_occlusion_colours(world):
    f = render_frame(world, (0.1, 0.5), 0.0, width=WIDTH)
    assert tuple(pixel(f, (0.5, 0.5))) == ARENA
    assert tuple(f[0, 0]) == (0, 0, 0)
    assert bool(world.occluded[164])
    assert tuple(pixel(f, world.centres[164].tolist())) == OCCLUSION


def test_y_is_flipped(world):
    # an occluded cell in the lower half of the arena must be drawn in the lower half of the frame
    ids = torch.nonzero(world.occluded & (world.centres[:, 1] < 0.3)).squeeze(-1)
    xy = world.centres[ids[0]].tolist()
    f = render_frame(world, (0.1, 0.5), 0.0, width=WIDTH)
    assert to_pixels(np.asarray(xy), WIDTH)[1] > frame_height(WIDTH) / 2
    assert tuple(pixel(f, xy)) == OCCLUSION


def test_prey_drawn_and_tensor_inputs(world):
    prey = (0.5, 0.5)
    empty = render_frame(world, (0.1, 0.5), 0.0, width=WIDTH)
    f = render_frame(world, torch.tensor(prey), torch.tensor(3775.0), width=WIDTH)
    assert tuple(pixel(empty, prey)) == ARENA
    assert tuple(pixel(f, prey)) != ARENA
    assert np.array_equal(f, render_frame(world, prey, 3775.0 - 3600.0, width=WIDTH))


def test_no_robot_when_predator_none(world):
    a = render_frame(world, (0.1, 0.5), 0.0, width=WIDTH)
    b = render_frame(world, (0.1, 0.5), 0.0, predator_xy=(0.6, 0.55), predator_heading=200.0, width=WIDTH)
    assert tuple(pixel(a, (0.6, 0.55))) == ARENA
    assert tuple(pixel(b, (0.6, 0.55))) != ARENA


def test_puff_colour_follows_cooldown(world):
    robot = (0.6, 0.55)
    probe = free_point(world, robot, 0.06)
    cooling = pixel(render_frame(world, (0.1, 0.5), 0.0, robot, 200.0, cooldown=0.5, width=WIDTH), probe)
    ready = pixel(render_frame(world, (0.1, 0.5), 0.0, robot, 200.0, cooldown=0.0, width=WIDTH), probe)
    assert cooling[0] > cooling[2] + 30
    assert ready[2] > ready[0] + 30


def test_visibility_shading(world):
    prey = (0.3, 0.45)
    f = render_frame(world, prey, 30.0, show_visibility=True, width=WIDTH)
    near = free_point(world, prey, 0.04)
    assert tuple(pixel(f, near)) == ARENA
    # a free point well inside a shadow: it and its 0.01-neighbourhood are all hidden from the prey
    g = torch.linspace(0.05, 0.95, 46, dtype=torch.float64)
    pts = torch.stack(torch.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    ring = torch.tensor([[0, 0], [0.01, 0], [-0.01, 0], [0, 0.01], [0, -0.01]], dtype=torch.float64)
    cand = pts.unsqueeze(1) + ring  # [N, 5, 2]
    p = torch.tensor(prey, dtype=torch.float64)
    occ = world.occluder_centres
    ok = (~geo.line_of_sight(p, cand, occ) & geo.point_in_arena(cand, 0.01)
          & ~geo.point_in_cells(cand, occ, geo.CELL_RADIUS + 0.01)).all(-1)
    assert ok.any()
    behind = pts[ok][0].tolist()
    shaded = pixel(f, behind)
    assert shaded.max() < ARENA[0] - 30 and shaded.min() > OCCLUSION[0] + 30
    assert tuple(pixel(render_frame(world, prey, 30.0, width=WIDTH), behind)) == ARENA


def test_trail_and_goal_drawn(world):
    base = render_frame(world, (0.1, 0.5), 0.0, goal_xy=None, width=WIDTH)
    f = render_frame(world, (0.1, 0.5), 0.0, trail=[(0.5, 0.3), (0.5, 0.7)], width=WIDTH)
    assert tuple(pixel(base, (0.95, 0.5))) == ARENA
    assert tuple(pixel(f, (0.95, 0.5))) != ARENA  # goal marker
    assert tuple(pixel(f, (0.5, 0.5))) != ARENA  # trail


def test_write_gif(world, tmp_path):
    frames = [render_frame(world, (0.1 + 0.1 * k, 0.5), 10.0 * k, width=200) for k in range(3)]
    path = write_video(frames, tmp_path / "ep.gif", fps=5)
    with Image.open(path) as im:
        assert im.n_frames == 3
        assert im.size == (200, frame_height(200))


def test_write_video_errors(world, tmp_path):
    frame = render_frame(world, (0.1, 0.5), 0.0, width=100)
    with pytest.raises(ValueError):
        write_video([frame], tmp_path / "ep.avi")
    with pytest.raises(ValueError):
        write_video([], tmp_path / "ep.gif")


def test_mp4_without_ffmpeg_plugin_raises(world, tmp_path):
    pytest.importorskip("imageio")
    try:
        import imageio_ffmpeg  # noqa: F401
        pytest.skip("imageio-ffmpeg is installed")
    except ImportError:
        pass
    with pytest.raises(RuntimeError, match="imageio-ffmpeg"):
        write_video([render_frame(world, (0.1, 0.5), 0.0, width=100)], tmp_path / "ep.mp4")


def test_write_mp4_with_ffmpeg_plugin(world, tmp_path):
    iio = pytest.importorskip("imageio.v3")
    pytest.importorskip("imageio_ffmpeg")
    frames = [render_frame(world, (0.1 + 0.1 * i, 0.5), 0.0, width=120) for i in range(4)]
    path = write_video(frames, tmp_path / "ep.mp4", fps=4)
    assert iio.imread(path).shape[0] == 4
