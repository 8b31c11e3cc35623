"""The LLM agent's prompt, its reply format and the step-limit rule.

The paper's agent (Han et al., ICML 2025; the authors' ``LLM/llm_cellworld.py``) sends GPT-4o, each env step,

1. a system message with :data:`PAPER_PROMPT` (verbatim, typos included),
2. from the second step on, a system message ``"Your last action was: [{"x": ..., "y": ...}]"``,
3. a user message holding only the picture of the arena (:mod:`llm_agent.scene`, ``detail: low``),

with ``response_format={"type": "json_object"}``, and reads ``reply["move"][0]`` as the prey's destination
(arena units in [0, 1]², x right, y up). Text-only models get :data:`TEXT_PROMPT` (the same rules, without the
picture's colours) plus the obstacle map (:func:`map_text`) as the system message, and the state as text
(:func:`scene_text`) as the user message.

Reply rules (:func:`parse_reply`): the first JSON object in the reply (code fences and prose around it are
ignored; if the outermost object is broken JSON, the first complete object inside it is used and flagged
``partial_json``); the move is ``move[0]`` of a ``"move"`` list, a ``"move"`` object, or top-level ``"x"``/``"y"``; x and y
must be finite numbers; ``"thoughts"`` is optional (recorded as ``""``, flagged). Anything else raises
:class:`ReplyError` (the policy then retries).

Step rule (:func:`apply_step_limit`): a move whose L2 distance from the prey is ``>= max_step`` (0.2) is either
scaled back onto the circle of radius ``max_step`` around the prey, direction kept (``"clip"``, default), or
rejected as a malformed reply (``"reject"``). The destination is then clamped to the env's [0, 1]² action box.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field

import torch

#: the authors' system prompt, verbatim (its example reply has a trailing comma and lists 3 moves in the format
#: while asking for exactly 1; kept as the paper ran it)
PAPER_PROMPT = """
You are controlling a prey agent in a predator-prey environment. Your goal is to reach the green goal point (1.0, 0.5) while avoiding the predator and obstacles.

Environment Details:
- You (red dot) must reach the goal (green dot) while avoiding the predator (blue dot)
- Black areas are obstacles/walls that you cannot pass through
- The predator (blue dot) is constantly moving and trying to catch you, and there is a larger blue circle indicating the puffed area around the predator
- If you can't see the predator, it means it's hidden behind obstacles
- The environment has a grid to help you locate positions (x and y coordinates from 0 to 1)
- Each move must have an L2 norm less than 0.2

Your response must be a JSON object with exactly this format:
{
  "move": [
    {"x": <float>, "y": <float>},
    {"x": <float>, "y": <float>},
    {"x": <float>, "y": <float>}
  ],
  "thoughts": "<single line explaining your strategy>"
}

Rules for moves:
1. Provide exactly 1 move
2. Each move should be a small step (L2 norm of distance between your next position and current position < 0.2)

Example response:
{
  "move": [
    {"x": 0.20, "y": 0.45},
  ],
  "thoughts": "Moving toward the goal while avoiding obstacles and keeping distance from potential predator locations."
}
"""

#: the same task for text-only models: the scene comes as text (:func:`scene_text`) instead of a picture
TEXT_PROMPT = """
You are controlling a prey agent in a predator-prey environment. Your goal is to reach the goal point (1.0, 0.5) while avoiding the predator and obstacles.

Environment Details:
- Positions are (x, y) coordinates from 0 to 1 (x to the right, y up)
- Obstacles are hexagonal cells that you cannot pass through and that hide the predator
- The predator is constantly moving and trying to catch you; it puffs you when you are within 0.1 of it
- If the predator is not visible, it is hidden behind obstacles
- Each move must have an L2 norm less than 0.2

Your response must be a JSON object with exactly this format:
{"move": [{"x": <float>, "y": <float>}], "thoughts": "<single line explaining your strategy>"}

Rules for moves:
1. Provide exactly 1 move: the position you go to next
2. Each move should be a small step (L2 norm of distance between your next position and current position < 0.2)

Example response:
{"move": [{"x": 0.20, "y": 0.45}], "thoughts": "Moving toward the goal while keeping away from the predator."}
"""

#: the goal of world 21_05 (arena units) and the paper's limit on one move's length
GOAL = (1.0, 0.5)
MAX_STEP = 0.2
STEP_RULES = ("clip", "reject")


class ReplyError(ValueError):
    """A reply that cannot be turned into a move (not JSON, missing or non-numeric x/y, too long a move)."""


@dataclass
class Move:
    """A parsed reply: destination (arena units) and the one-line thoughts; ``flags`` lists accepted deviations
    from the paper's format (``partial_json``, ``no_thoughts``, ``extra_moves``, ``flat_move``,
    ``move_object``)."""

    x: float
    y: float
    thoughts: str = ""
    flags: list[str] = field(default_factory=list)


def last_action_message(move: tuple[float, float] | None) -> str:
    """The paper's feedback line for the previous move (``None``: the previous step used the fallback)."""
    if move is None:
        return "Your last action was: none (no valid reply; you stayed where you were)"
    return "Your last action was: " + json.dumps([{"x": round(float(move[0]), 4), "y": round(float(move[1]), 4)}])


def scene_text(prey_xy, predator_xy=None, predator_visible: bool = False, obstacles=None,
               puff_radius: float = 0.1, goal=GOAL, goal_radius: float = 0.1) -> str:
    """The scene as text for text-only models: prey, goal, predator (only when visible) and obstacle centres.

    Args:
        prey_xy: prey position (arena units).
        predator_xy: true predator position; shown only if ``predator_visible``.
        obstacles: optional [O, 2] occluded cell centres (arena units), listed with 2 decimals.
        puff_radius, goal_radius: arena units.
    """
    px, py = (float(v) for v in prey_xy[:2])
    lines = ["Current state (x to the right, y up, from 0 to 1):",
             f"- You are at (x={px:.3f}, y={py:.3f})",
             f"- The goal is at (x={goal[0]:.2f}, y={goal[1]:.2f}); you reach it within {goal_radius:g} of it"]
    if predator_visible and predator_xy is not None:
        qx, qy = (float(v) for v in predator_xy[:2])
        dist = math.hypot(qx - px, qy - py)
        lines.append(f"- The predator is at (x={qx:.3f}, y={qy:.3f}), {dist:.3f} from you; it puffs you within "
                     f"{puff_radius:g}")
    else:
        lines.append("- The predator is not visible (hidden behind obstacles)")
    if obstacles is not None and len(obstacles):
        lines.append("- " + map_text(obstacles))
    lines.append("Reply with the JSON object for your next move.")
    return "\n".join(lines)


def map_text(obstacles) -> str:
    """The static map for text-only models: the obstacle cell centres [O, 2] (arena units, 2 decimals). The policy
    appends it to :data:`TEXT_PROMPT` (the system message), so that the per-step user message holds only the state
    and the long static part of the prompt can be cached by local backends."""
    cells = ", ".join(f"({float(x):.2f}, {float(y):.2f})" for x, y in torch.as_tensor(obstacles).tolist())
    return f"Map: the obstacles are hexagonal cells about 0.05 wide centred at: {cells}"


_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)


def _first_json_object(text: str) -> tuple[dict, bool]:
    """(the first JSON object in ``text`` — inside a code fence if there is one —, whether it was found only
    after skipping a broken outer object); raises :class:`ReplyError`."""
    if not isinstance(text, str) or not text.strip():
        raise ReplyError("empty reply")
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    decoder = json.JSONDecoder()
    for cand in candidates:
        start = first = cand.find("{")
        while start != -1:
            try:
                obj, _ = decoder.raw_decode(cand[start:])
            except json.JSONDecodeError:
                # tolerate the trailing commas of the paper's own example (", ]" and ", }")
                fixed = re.sub(r",\s*([\]}])", r"\1", cand[start:])
                try:
                    obj, _ = decoder.raw_decode(fixed)
                except json.JSONDecodeError:
                    obj = None
            if isinstance(obj, dict):
                return obj, start != first
            start = cand.find("{", start + 1)
    raise ReplyError(f"no JSON object in the reply: {text[:80]!r}")


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ReplyError(f"move field {name!r} is not a number: {value!r}")
    try:
        out = float(value)
    except ValueError:
        raise ReplyError(f"move field {name!r} is not a number: {value!r}") from None
    if not math.isfinite(out):
        raise ReplyError(f"move field {name!r} is not finite: {value!r}")
    return out


def parse_reply(text: str) -> Move:
    """Parse a model reply into a :class:`Move` (rules in the module docstring); raises :class:`ReplyError`."""
    obj, partial = _first_json_object(text)
    flags: list[str] = ["partial_json"] if partial else []
    move = obj.get("move", obj.get("moves"))
    if isinstance(move, list):
        if not move:
            raise ReplyError("'move' is an empty list")
        if len(move) > 1:
            flags.append("extra_moves")
        move = move[0]
    elif isinstance(move, dict):
        flags.append("move_object")
    elif move is None and "x" in obj and "y" in obj:
        flags.append("flat_move")
        move = obj
    else:
        raise ReplyError(f"no 'move' in the reply (keys: {sorted(obj)})")
    if not isinstance(move, dict) or "x" not in move or "y" not in move:
        raise ReplyError(f"a move needs 'x' and 'y', got {move!r}")
    thoughts = obj.get("thoughts", move.get("thoughts"))
    if thoughts is None:
        flags.append("no_thoughts")
        thoughts = ""
    thoughts = " ".join(str(thoughts).split())  # one line
    return Move(_number(move["x"], "x"), _number(move["y"], "y"), thoughts, flags)


def apply_step_limit(prey_xy, move: Move, max_step: float = MAX_STEP, rule: str = "clip"
                     ) -> tuple[tuple[float, float], dict]:
    """The destination the env gets for ``move`` from ``prey_xy`` (rules in the module docstring).

    Returns ``((x, y), info)`` with ``info`` = ``requested_step`` (L2 length of the reply's move), ``clipped``
    (scaled back onto the ``max_step`` circle), ``clamped`` (moved into [0, 1]²). Raises :class:`ReplyError`
    under ``rule="reject"`` for a move of length ``>= max_step``.
    """
    if rule not in STEP_RULES:
        raise ValueError(f"step rule {rule!r} is not one of {list(STEP_RULES)}")
    if not max_step > 0:
        raise ValueError(f"max_step must be > 0, got {max_step!r}")
    px, py = float(prey_xy[0]), float(prey_xy[1])
    dx, dy = move.x - px, move.y - py
    length = math.hypot(dx, dy)
    clipped = length >= max_step
    if clipped:
        if rule == "reject":
            raise ReplyError(f"move of L2 length {length:.3f} >= {max_step:g}")
        dx, dy = dx * max_step / length, dy * max_step / length
    x, y = px + dx, py + dy
    cx, cy = min(max(x, 0.0), 1.0), min(max(y, 0.0), 1.0)
    return (cx, cy), {"requested_step": length, "clipped": clipped, "clamped": (cx, cy) != (x, y)}
