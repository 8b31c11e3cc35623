"""The LLM agent's reply parsing, step-limit rule, scene text and picture."""
import json
import math

import numpy as np
import pytest
import torch

from cellworld.world import World
from llm_agent.prompt import (
    MAX_STEP,
    PAPER_PROMPT,
    TEXT_PROMPT,
    Move,
    ReplyError,
    apply_step_limit,
    last_action_message,
    parse_reply,
    scene_text,
)
from llm_agent.scene import png_data_url, render_scene

torch.set_num_threads(1)


def test_paper_format_round_trip():
    text = json.dumps({"move": [{"x": 0.2, "y": 0.45}], "thoughts": "Moving toward the goal."})
    m = parse_reply(text)
    assert (m.x, m.y, m.thoughts, m.flags) == (0.2, 0.45, "Moving toward the goal.", [])


def test_the_papers_own_example_reply_parses_despite_its_trailing_comma():
    example = PAPER_PROMPT.split("Example response:")[1]
    m = parse_reply(example)
    assert (m.x, m.y) == (0.20, 0.45) and m.thoughts.startswith("Moving toward the goal")


@pytest.mark.parametrize("text", [
    '```json\n{"move": [{"x": 0.3, "y": 0.5}], "thoughts": "go"}\n```',
    'Sure! Here is my move:\n```\n{"move": [{"x": 0.3, "y": 0.5}], "thoughts": "go"}\n```\nGood luck.',
    'My move is {"move": [{"x": "0.3", "y": 0.5}], "thoughts": "go"} as requested.',
])
def test_code_fences_prose_and_numeric_strings(text):
    m = parse_reply(text)
    assert (m.x, m.y, m.thoughts) == (0.3, 0.5, "go")


def test_accepted_variants_are_flagged():
    assert parse_reply('{"x": 0.1, "y": 0.2, "thoughts": "t"}').flags == ["flat_move"]
    assert parse_reply('{"move": {"x": 0.1, "y": 0.2}, "thoughts": "t"}').flags == ["move_object"]
    m = parse_reply('{"move": [{"x": 0.1, "y": 0.2}, {"x": 0.9, "y": 0.9}], "thoughts": "t"}')
    assert (m.x, m.y) == (0.1, 0.2) and m.flags == ["extra_moves"]  # the paper reads move[0]
    m = parse_reply('{"move": [{"x": 0.1, "y": 0.2}]}')
    assert m.thoughts == "" and m.flags == ["no_thoughts"]
    # a broken outer object (as a small model writes it): the first complete inner object is the move
    m = parse_reply('{"move": [{"x": 0.04, "y": 0.5}, "thoughts": "oops"},')
    assert (m.x, m.y) == (0.04, 0.5) and "partial_json" in m.flags


def test_thoughts_become_one_line():
    assert parse_reply('{"move": [{"x": 0, "y": 1}], "thoughts": "a\\n  b\\tc"}').thoughts == "a b c"


@pytest.mark.parametrize("text, message", [
    ("", "empty"),
    ("I will go right.", "no JSON object"),
    ("{not json at all", "no JSON object"),
    ('["x", 0.1]', "no JSON object"),
    ('{"thoughts": "no move here"}', "no 'move'"),
    ('{"move": [], "thoughts": "t"}', "empty list"),
    ('{"move": [{"x": 0.1}], "thoughts": "t"}', "needs 'x' and 'y'"),
    ('{"move": [{"x": "left", "y": 0.1}]}', "not a number"),
    ('{"move": [{"x": true, "y": 0.1}]}', "not a number"),
    ('{"move": [{"x": null, "y": 0.1}]}', "not a number"),
    ('{"move": [{"x": NaN, "y": 0.1}]}', "not finite"),
    ('{"move": "up"}', "no 'move'"),
])
def test_malformed_replies_raise_reply_error(text, message):
    with pytest.raises(ReplyError, match=message):
        parse_reply(text)


def test_short_moves_pass_unchanged():
    dest, info = apply_step_limit((0.5, 0.5), Move(0.6, 0.55))
    assert dest == pytest.approx((0.6, 0.55)) and not info["clipped"] and not info["clamped"]
    assert info["requested_step"] == pytest.approx(math.hypot(0.1, 0.05))


def test_over_long_move_is_scaled_back_onto_the_circle_keeping_its_direction():
    dest, info = apply_step_limit((0.2, 0.5), Move(0.8, 0.9))
    d = (dest[0] - 0.2, dest[1] - 0.5)
    assert math.hypot(*d) == pytest.approx(MAX_STEP) and info["clipped"]
    assert d[1] / d[0] == pytest.approx(0.4 / 0.6)  # same direction
    assert info["requested_step"] == pytest.approx(math.hypot(0.6, 0.4))
    # exactly on the limit counts as too long ("less than 0.2")
    assert apply_step_limit((0.0, 0.5), Move(0.2, 0.5))[1]["clipped"]


def test_reject_rule_raises_and_destination_is_clamped_to_the_action_box():
    with pytest.raises(ReplyError, match="L2 length"):
        apply_step_limit((0.2, 0.5), Move(0.8, 0.9), rule="reject")
    dest, info = apply_step_limit((0.05, 0.5), Move(-0.05, 0.5))
    assert dest == pytest.approx((0.0, 0.5)) and info["clamped"] and not info["clipped"]
    with pytest.raises(ValueError, match="step rule"):
        apply_step_limit((0.5, 0.5), Move(0.5, 0.5), rule="bounce")
    with pytest.raises(ValueError, match="max_step"):
        apply_step_limit((0.5, 0.5), Move(0.5, 0.5), max_step=0)


def test_last_action_message_is_the_papers_json_list():
    msg = last_action_message((0.2, 0.45))
    assert msg.startswith("Your last action was: ")
    assert json.loads(msg.split(": ", 1)[1]) == [{"x": 0.2, "y": 0.45}]
    assert "none" in last_action_message(None)


def test_scene_text_shows_the_predator_only_when_visible():
    world = World.load("21_05")
    seen = scene_text((0.05, 0.5), (0.3, 0.5), True, world.occluder_centres)
    hidden = scene_text((0.05, 0.5), (0.3, 0.5), False, world.occluder_centres)
    assert "You are at (x=0.050, y=0.500)" in seen and "predator is at (x=0.300, y=0.500), 0.250 from you" in seen
    assert "not visible" in hidden and "0.300" not in hidden
    assert seen.count("), (") == world.occluder_centres.shape[0] - 1  # every obstacle listed
    assert "Obstacle" not in scene_text((0.05, 0.5))
    assert "JSON" in TEXT_PROMPT and "0.2" in TEXT_PROMPT


def _pixel(img, xy, size=512):
    left, span = int(0.08 * size), size - int(0.08 * size) - int(0.04 * size)
    top = int(0.06 * size)
    return img[round(top + (1 - xy[1]) * span), round(left + xy[0] * span)]


def test_picture_draws_you_red_goal_green_predator_blue_only_when_visible():
    world = World.load("21_05")
    seen = render_scene(world, (0.3, 0.6), (0.6, 0.3), True)
    hidden = render_scene(world, (0.3, 0.6), (0.6, 0.3), False)
    assert seen.shape == (512, 512, 3) and seen.dtype == np.uint8
    r, g, b = (int(v) for v in _pixel(seen, (0.3, 0.6)))
    assert r > 200 and g < 60 and b < 60  # you: red
    r, g, b = (int(v) for v in _pixel(seen, (0.6, 0.3)))
    assert b > 200 and r < 60  # predator: blue
    r, g, b = (int(v) for v in _pixel(hidden, (0.6, 0.3)))
    assert not (b > 200 and r < 60)  # hidden: not drawn
    r, g, b = (int(v) for v in _pixel(seen, (0.99, 0.5)))
    assert g > r and g > b  # goal: green
    assert not np.array_equal(seen, hidden)
    occ = world.occluder_centres[0].tolist()
    assert _pixel(seen, occ).max() < 30  # obstacles: black
    assert png_data_url(seen).startswith("data:image/png;base64,")
    with pytest.raises(ValueError, match="size"):
        render_scene(world, (0.3, 0.6), size=64)
