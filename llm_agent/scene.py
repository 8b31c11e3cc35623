"""The picture the vision LLM sees each step, drawn like the paper's (Pillow only).

The authors drew the arena with ``cellworld.Display`` plus matplotlib (axes with ticks every 0.05 and a dashed
grid), the prey as a red dot labelled "you", the goal as a green disc of radius 0.05 labelled "goal", and — only
while the prey sees it — the predator as a blue dot labelled "predator" inside its translucent blue puff circle
(radius 0.1), under a title saying whether the predator is visible. The colours are the ones the prompt names
(:data:`llm_agent.prompt.PAPER_PROMPT`): red you, green goal, blue predator, black obstacles.

Here the image is square (``size`` pixels, 512 by default: what OpenAI's ``detail: low`` resizes to), the plot
area spans x, y in [0, 1] (arena units, y up) with a dashed grid every 0.05 and tick labels every 0.1.
"""
from __future__ import annotations

import base64
import io

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont

from cellworld import geometry as geo

WHITE = (255, 255, 255)
ARENA_FILL = (245, 245, 245)
ARENA_EDGE = (120, 120, 120)
OBSTACLE = (0, 0, 0)
GRID = (170, 170, 170)
YOU = (220, 20, 20)
GOAL = (0, 160, 0)
PREDATOR = (20, 40, 230)
TITLE_VISIBLE = "Cellworld with you and predator"
TITLE_HIDDEN = "Cellworld with you, but you don't know where the predator is"


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font only
        return ImageFont.load_default()


def render_scene(world, prey_xy, predator_xy=None, predator_visible: bool = False, size: int = 512,
                 puff_radius: float = 0.1, goal_xy=(1.0, 0.5), goal_marker_radius: float = 0.05,
                 grid_step: float = 0.05) -> np.ndarray:
    """The LLM's view of one arena state as an [size, size, 3] uint8 array.

    Args:
        world: a :class:`cellworld.world.World` (occluded cells drawn black).
        prey_xy: prey position (arena units).
        predator_xy: true predator position; drawn (with its puff circle) only if ``predator_visible``.
        size: image width = height in pixels (>= 128).
        puff_radius: radius of the predator's puff circle (arena units).
        goal_xy, goal_marker_radius: goal disc (arena units; 0.05 as in the paper's picture — the goal area
            itself is 0.1).
        grid_step: spacing of the dashed grid lines (arena units); tick labels every 2 lines.
    """
    size = int(size)
    if size < 128:
        raise ValueError(f"scene size must be >= 128 pixels, got {size}")
    left, right, top, bottom = int(0.08 * size), int(0.04 * size), int(0.06 * size), int(0.06 * size)  # square plot
    span_x, span_y = size - left - right, size - top - bottom

    def px(x, y):
        return left + float(x) * span_x, top + (1.0 - float(y)) * span_y

    def disc(draw, centre, radius, **kw):
        cx, cy = px(*centre)
        rx, ry = radius * span_x, radius * span_y
        draw.ellipse([cx - rx, cy - ry, cx + rx, cy + ry], **kw)

    font, small = _font(max(10, size // 32)), _font(max(8, size // 48))
    img = Image.new("RGB", (size, size), WHITE)
    d = ImageDraw.Draw(img)
    d.polygon([px(x, y) for x, y in geo.arena_vertices().tolist()], fill=ARENA_FILL, outline=ARENA_EDGE)
    # dashed grid and tick labels
    n = round(1.0 / grid_step)
    dash = max(2, size // 128)
    for k in range(n + 1):
        v = k * grid_step
        x0, y0 = px(v, 0.0)
        _, y1 = px(v, 1.0)
        for y in np.arange(y1, y0, 2 * dash):
            d.line([(x0, y), (x0, min(y + dash, y0))], fill=GRID)
        xa, ya = px(0.0, v)
        xb, _ = px(1.0, v)
        for x in np.arange(xa, xb, 2 * dash):
            d.line([(x, ya), (min(x + dash, xb), ya)], fill=GRID)
        if k % 2 == 0:
            d.text((x0, y0 + 2), f"{v:.1f}", fill=(0, 0, 0), font=small, anchor="mt")
            d.text((xa - 3, ya), f"{v:.1f}", fill=(0, 0, 0), font=small, anchor="rm")
    occ = world.occluder_centres.detach().to("cpu", torch.float64)
    if occ.numel():
        for hexagon in geo.hexagon_vertices(occ).tolist():
            d.polygon([px(x, y) for x, y in hexagon], fill=OBSTACLE)
    # goal, predator (only when visible), you
    over = Image.new("RGBA", img.size, (0, 0, 0, 0))
    od = ImageDraw.Draw(over)
    disc(od, goal_xy, goal_marker_radius, fill=GOAL + (128,))
    shown = predator_visible and predator_xy is not None
    if shown:
        disc(od, predator_xy[:2], puff_radius, fill=PREDATOR + (110,))
    img = Image.alpha_composite(img.convert("RGBA"), over).convert("RGB")
    d = ImageDraw.Draw(img)
    dot = 0.015
    d.text(px(*goal_xy), "goal", fill=GOAL, font=font, anchor="rb")
    if shown:
        disc(d, predator_xy[:2], dot, fill=PREDATOR)
        d.text(px(*predator_xy[:2]), "predator", fill=PREDATOR, font=font, anchor="lb")
    disc(d, prey_xy[:2], dot, fill=YOU)
    d.text(px(*prey_xy[:2]), "you", fill=YOU, font=font, anchor="lb")
    d.text((left, top // 2), TITLE_VISIBLE if shown else TITLE_HIDDEN, fill=(0, 0, 0), font=font, anchor="lm")
    return np.asarray(img, dtype=np.uint8).copy()


def png_data_url(image: np.ndarray) -> str:
    """An RGB uint8 image as a ``data:image/png;base64,...`` URL (the OpenAI image_url format)."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")
