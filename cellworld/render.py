"""Frame rendering and video writing for the BotEvade arena (Pillow only, no pygame).

Colours and shapes follow the original ``cellworld_game`` renderer: black background, arena hexagon grey
(210, 210, 210), occluded cells dark (50, 50, 50), the mouse as its rhombus body polygon, the robot as its
six-vertex body polygon and the puff range as a translucent circle around the robot (red while the puff is
cooling down, blue when it is ready) with a blue outline. Additions for readability: the mouse is drawn
enlarged (×1.6) with a nose marker, a faint goal marker, an optional prey trail and optional shading of the
arena part not visible from the prey.

Canonical units are arena units in [0, 1]² (x right, y up). A frame is ``width`` pixels wide and
``H = ⌊width·√3/2⌋`` high (800 × 692, as the original window); the mapping to pixels is the original
CoordinateConverter's: ``px = x·width``, ``py = (1 − y)·width − (width − H)/2``.
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np
import torch
from PIL import Image, ImageDraw

from . import geometry as geo

BACKGROUND = (0, 0, 0)
ARENA = (210, 210, 210)
OCCLUSION = (50, 50, 50)
#: arena shading where it is hidden from the prey (``show_visibility``)
HIDDEN = (140, 140, 140)
PREY = (30, 120, 255)
PREY_NOSE = (0, 20, 90)
PREDATOR = (210, 30, 30)
PUFF_COOLING = (255, 0, 0, 70)
PUFF_READY = (0, 0, 255, 70)
PUFF_OUTLINE = (0, 0, 255, 255)
GOAL = (0, 170, 0)
TRAIL = (30, 120, 255, 160)

#: mouse body polygon (arena units, heading along +x) and its drawing magnification
PREY_BODY = ((0.015, 0.0), (0.0, 0.005), (-0.015, 0.0), (0.0, -0.005))
PREY_SCALE = 1.6
#: robot body polygon (arena units, heading along +x)
PREDATOR_BODY = ((0.02, 0.013), (-0.02, 0.013), (-0.02, -0.013), (0.02, -0.013), (0.025, -0.01), (0.025, 0.01))


def frame_height(width: int) -> int:
    """Frame height in pixels for a frame ``width`` pixels wide: ⌊width·√3/2⌋ (692 for 800, as in the original
    window; rounding would give 693)."""
    return int(width * math.sqrt(3) / 2)


def to_pixels(xy, width: int = 800) -> np.ndarray:
    """Canonical points [..., 2] → pixel coordinates [..., 2] (float, y flipped, square centred vertically)."""
    xy = _array(xy)
    h = frame_height(width)
    px = xy[..., 0] * width
    py = (1.0 - xy[..., 1]) * width - (width - h) / 2
    return np.stack([px, py], -1)


def _array(a) -> np.ndarray:
    if isinstance(a, torch.Tensor):
        a = a.detach().cpu().numpy()
    return np.asarray(a, dtype=np.float64)


def _point(a) -> tuple[float, float]:
    return float(a[0]), float(a[1])


def _polygon(body, centre, heading_deg: float, scale: float = 1.0) -> np.ndarray:
    """Body polygon [N, 2] (canonical) rotated by ``heading_deg`` (degrees, CCW from +x) and placed at ``centre``."""
    t = math.radians(float(heading_deg))
    c, s = math.cos(t), math.sin(t)
    b = np.asarray(body, dtype=np.float64) * scale
    return np.stack([centre[0] + c * b[:, 0] - s * b[:, 1], centre[1] + s * b[:, 0] + c * b[:, 1]], -1)


def _hidden_map(world, prey_xy, width: int, height: int, step: int) -> np.ndarray:
    """Fraction [height, width] in [0, 1] of each pixel hidden from the prey: exact line of sight evaluated every
    ``step`` pixels (at pixel centres) and bilinearly upscaled. Samples outside the arena or inside an occluder
    take the mean of their valid neighbours, so the upscaling leaves no fringe along walls and occluders."""
    cols, rows = -(-width // step), -(-height // step)
    px = (np.arange(cols) * step + step / 2) / width
    py = 1.0 - ((np.arange(rows) * step + step / 2) + (width - height) / 2) / width
    gx, gy = np.meshgrid(px, py)  # [rows, cols], row 0 at the top
    pts = torch.from_numpy(np.stack([gx, gy], -1).astype(np.float32))
    occ = world.occluder_centres.detach().to("cpu", torch.float32)
    hidden = np.zeros((rows, cols), dtype=np.float32)
    valid = geo.point_in_arena(pts)
    if occ.numel():
        valid &= ~geo.point_in_cells(pts, occ)
        prey = torch.tensor(prey_xy, dtype=torch.float32)
        hidden[valid.numpy()] = (~geo.line_of_sight(prey, pts[valid], occ)).numpy()
    v = valid.numpy().astype(np.float32)
    hp, vp = np.pad(hidden * v, 1), np.pad(v, 1)
    total = sum(hp[i:i + rows, j:j + cols] for i in range(3) for j in range(3))
    count = sum(vp[i:i + rows, j:j + cols] for i in range(3) for j in range(3))
    hidden = np.where((v == 0) & (count > 0), total / np.maximum(count, 1), hidden)
    low = Image.fromarray(np.round(hidden * 255).astype(np.uint8))
    up = low.resize((cols * step, rows * step), Image.BILINEAR)
    return np.asarray(up, dtype=np.float32)[:height, :width] / 255.0


def render_frame(world, prey_xy, prey_heading, predator_xy=None, predator_heading=None, predator_visible=True,
                 cooldown=0.0, puff_radius=0.1, show_visibility=False, width=800, trail=None,
                 goal_xy=(1.0, 0.5), goal_radius=0.1) -> np.ndarray:
    """Render one arena frame as an [H, W, 3] uint8 array (H = ⌊width·√3/2⌋).

    Args:
        world: a :class:`cellworld.world.World` (occlusions drawn from ``world.occluded``).
        prey_xy, prey_heading: prey position (canonical units) and heading (degrees, CCW from +x, any winding).
        predator_xy, predator_heading: robot position/heading; ``None`` position → no robot drawn.
        predator_visible: whether the prey sees the robot; an unseen robot is drawn faded.
        cooldown: puff cooldown (s); > 0 → red puff circle, else blue.
        puff_radius: puff circle radius (canonical units).
        show_visibility: shade the arena part not visible from the prey.
        width: frame width in pixels.
        trail: optional past prey positions [T, 2] (canonical), drawn as a thin polyline.
        goal_xy, goal_radius: goal marker centre and radius (canonical units).
    Inputs may be python numbers/sequences, numpy arrays or torch tensors.
    """
    width = int(width)
    height = frame_height(width)
    prey = _point(prey_xy)
    lw = max(1, int(round(width / 400)))  # 2 px at width 800

    def pix(xy) -> list[tuple[float, float]]:
        return [tuple(p) for p in to_pixels(np.reshape(xy, (-1, 2)), width).tolist()]

    def circle_box(centre, radius):
        (cx, cy), = pix(centre)
        r = radius * width
        return [cx - r, cy - r, cx + r, cy + r]

    # arena and its visibility shading
    img = Image.new("RGB", (width, height), BACKGROUND)
    arena_poly = pix(geo.arena_vertices().numpy())
    ImageDraw.Draw(img).polygon(arena_poly, fill=ARENA)
    if show_visibility:
        mask = Image.new("L", (width, height), 0)
        ImageDraw.Draw(mask).polygon(arena_poly, fill=255)
        a = _hidden_map(world, prey, width, height, step=4) * (np.asarray(mask) > 0)
        arr = np.asarray(img, dtype=np.float32)
        arr = arr * (1 - a[..., None]) + np.asarray(HIDDEN, np.float32) * a[..., None]
        img = Image.fromarray(np.round(arr).astype(np.uint8))

    draw = ImageDraw.Draw(img)
    occ_centres = world.centres[world.occluded].detach().cpu().to(torch.float64)
    if occ_centres.numel():
        for hexagon in geo.hexagon_vertices(occ_centres).numpy():
            draw.polygon(pix(hexagon), fill=OCCLUSION)

    # translucent overlays: goal, trail, puff
    over = Image.new("RGBA", (width, height), (0, 0, 0, 0))
    od = ImageDraw.Draw(over)
    if goal_xy is not None:
        od.ellipse(circle_box(_point(goal_xy), float(goal_radius)), fill=GOAL + (45,), outline=GOAL + (140,),
                   width=lw)
    if trail is not None:
        t = _array(trail).reshape(-1, 2)
        if len(t) >= 2:
            od.line(pix(t), fill=TRAIL, width=max(1, lw // 2), joint="curve")
    if predator_xy is not None:
        fill = PUFF_COOLING if float(cooldown) > 0 else PUFF_READY
        if not predator_visible:
            fill = fill[:3] + (fill[3] // 2,)
        od.ellipse(circle_box(_point(predator_xy), float(puff_radius)), fill=fill, outline=PUFF_OUTLINE, width=lw)
    img = Image.alpha_composite(img.convert("RGBA"), over)

    # bodies
    bodies = Image.new("RGBA", (width, height), (0, 0, 0, 0))
    bd = ImageDraw.Draw(bodies)
    if predator_xy is not None:
        heading = 0.0 if predator_heading is None else float(predator_heading)
        alpha = 255 if predator_visible else 110
        bd.polygon(pix(_polygon(PREDATOR_BODY, _point(predator_xy), heading)), fill=PREDATOR + (alpha,),
                   outline=(60, 0, 0, alpha))
    heading = float(prey_heading)
    bd.polygon(pix(_polygon(PREY_BODY, prey, heading, PREY_SCALE)), fill=PREY + (255,), outline=PREY_NOSE + (255,))
    nose = _polygon([PREY_BODY[0]], prey, heading, PREY_SCALE)[0]
    bd.ellipse(circle_box(nose, 0.0035), fill=PREY_NOSE + (255,))
    img = Image.alpha_composite(img, bodies)
    return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()


def write_video(frames: Sequence[np.ndarray], path, fps: float = 4) -> str:
    """Write [H, W, 3] uint8 frames to ``path`` at ``fps`` frames per second and return the path.

    ``.gif`` uses Pillow (loops forever); ``.mp4`` uses imageio's ffmpeg plugin (``pip install imageio-ffmpeg``).
    """
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("write_video needs at least one frame")
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".gif":
        images = [Image.fromarray(np.ascontiguousarray(f[..., :3])) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    elif ext == ".mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401  (the ffmpeg backend imageio needs for .mp4)
        except ImportError as e:
            raise RuntimeError("writing .mp4 needs imageio with its ffmpeg plugin: `pip install imageio-ffmpeg`, "
                               "or write a .gif instead") from e
        with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1) as writer:
            for f in frames:  # yuv420p needs even dimensions: pad with one black row/column if odd
                f = f[..., :3]
                writer.append_data(np.pad(f, ((0, f.shape[0] % 2), (0, f.shape[1] % 2), (0, 0))))
    else:
        raise ValueError(f"unsupported video extension {ext!r} (use .gif or .mp4)")
    return path
