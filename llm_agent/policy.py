"""``LLMPolicy``: a chat model drives the prey, one env step per reply, as in the paper.

Each call (one batched env step) loops over the N envs in Python (the model calls dominate). For env i it

1. builds the paper's messages (:mod:`llm_agent.prompt`): the system prompt, ``"Your last action was: ..."`` from
   the second step of an episode on (the move actually executed, after the step rule), and the scene — the
   picture (:func:`llm_agent.scene.render_scene`, as a PNG data URL) for vision backends, else
   :func:`llm_agent.prompt.scene_text` (text mode: the obstacle map is appended to the system prompt);
2. asks the backend, parses the reply and applies the 0.2 step rule;
3. on a reply that cannot be used (not JSON, no x/y, or a too-long move under ``step_rule="reject"``) appends the
   reply and a correction request to the conversation and asks again, at most ``max_retries`` times;
4. if no attempt succeeds, takes the **fallback action: stay in place** (the env's wait flag: action
   ``(x, y, 1)`` at the prey's position, i.e. the env's stay-with-jitter move), and reports ``none`` as the last
   action next step. A backend failure (:class:`~llm_agent.backends.BackendError`: the endpoint down, a 401,
   a garbage answer, its own retries exhausted) counts as an unusable attempt, is logged, and is recorded in the
   step's ``errors``: the run goes on.

The env action is ``(x, y, wait=0)`` with (x, y) the destination in arena units (the env snaps it to the nearest
free cell and walks there). Every step appends a row to :attr:`records` (thoughts, reply, latency, token counts,
attempts, errors); :meth:`stats` summarises them.
"""
from __future__ import annotations

import logging
import time

import torch
from tensordict import TensorDictBase

from .backends import BackendError, ChatBackend
from .prompt import (
    GOAL,
    MAX_STEP,
    PAPER_PROMPT,
    STEP_RULES,
    TEXT_PROMPT,
    ReplyError,
    apply_step_limit,
    last_action_message,
    map_text,
    parse_reply,
    scene_text,
)
from .scene import png_data_url, render_scene

log = logging.getLogger(__name__)
REPAIR = ("Your reply could not be used ({error}). Answer with only the JSON object "
          '{{"move": [{{"x": <float>, "y": <float>}}], "thoughts": "<one line>"}}, with a move shorter than 0.2.')


class LLMPolicy:
    """A TensorDict policy for :func:`cellworld.trajectory.record_episodes` (writes ``"action"`` [N, 3]).

    Args:
        backend: a :class:`llm_agent.backends.ChatBackend`.
        world: the :class:`cellworld.world.World` (obstacles for the picture / text scene).
        vision: send the picture (True) or the text scene (False); None → ``backend.vision``.
        max_step: the L2 step limit (arena units; paper 0.2).
        step_rule: ``"clip"`` (scale back onto the limit) or ``"reject"`` (retry) for too-long moves.
        max_retries: extra attempts per step after an unusable reply (>= 0).
        image_size: picture size in pixels.
        text_obstacles: list the obstacle centres (the map) in the text-mode system message.
        puff_radius, goal, goal_radius: arena geometry (arena units) for the picture and text.
        seed: base seed of the backend's sampling (call k uses ``seed + k``).
        device: device of the returned actions.
        keep_messages: store each step's final message list in its record (large for vision: base64 images).
    """

    def __init__(self, backend: ChatBackend, world, vision: bool | None = None, max_step: float = MAX_STEP,
                 step_rule: str = "clip", max_retries: int = 2, image_size: int = 512, text_obstacles: bool = True,
                 puff_radius: float = 0.1, goal=GOAL, goal_radius: float = 0.1, seed: int = 0, device="cpu",
                 keep_messages: bool = False):
        if step_rule not in STEP_RULES:
            raise ValueError(f"step_rule must be one of {list(STEP_RULES)}, got {step_rule!r}")
        if int(max_retries) < 0:
            raise ValueError(f"max_retries must be >= 0, got {max_retries}")
        if not float(max_step) > 0:
            raise ValueError(f"max_step must be > 0, got {max_step}")
        self.backend, self.world = backend, world
        self.vision = backend.vision if vision is None else bool(vision)
        if self.vision and not backend.vision:
            raise ValueError(f"backend {backend.name!r} takes no images: use vision=False (the text scene) or a "
                             "vision backend")
        self.max_step, self.step_rule, self.max_retries = float(max_step), step_rule, int(max_retries)
        self.image_size, self.text_obstacles = int(image_size), bool(text_obstacles)
        self.puff_radius, self.goal, self.goal_radius = float(puff_radius), tuple(goal), float(goal_radius)
        self.seed, self.device, self.keep_messages = int(seed), torch.device(device), bool(keep_messages)
        self.records: list[dict] = []
        self.calls = 0  # batched policy calls so far (= record_episodes' step index)
        self.model_calls = 0
        self._last: dict[int, tuple[float, float] | None] = {}
        self._episode: dict[int, int] = {}
        self._step: dict[int, int] = {}

    # ------------------------------------------------------------------ messages
    def messages(self, prey_xy, predator_xy, predator_visible: bool, last_move, first_step: bool) -> list[dict]:
        """The paper's message list for one state (see the module docstring)."""
        system = PAPER_PROMPT if self.vision else TEXT_PROMPT
        if not self.vision and self.text_obstacles:
            system = system + "\n" + map_text(self.world.occluder_centres) + "\n"
        msgs = [{"role": "system", "content": system}]
        if not first_step:
            msgs.append({"role": "system", "content": last_action_message(last_move)})
        if self.vision:
            image = render_scene(self.world, prey_xy, predator_xy, predator_visible, size=self.image_size,
                                 puff_radius=self.puff_radius, goal_xy=self.goal)
            content = [{"type": "image_url", "image_url": {"url": png_data_url(image), "detail": "low"}}]
        else:
            content = scene_text(prey_xy, predator_xy, predator_visible, None, self.puff_radius, self.goal,
                                 self.goal_radius)
        msgs.append({"role": "user", "content": content})
        return msgs

    # ------------------------------------------------------------------ one decision
    def decide(self, prey_xy, predator_xy, predator_visible: bool, last_move, first_step: bool) -> dict:
        """Ask the model for one move; return the step record (``action`` = (x, y, wait))."""
        msgs = self.messages(prey_xy, predator_xy, predator_visible, last_move, first_step)
        rec = {"attempts": 0, "errors": [], "latency_s": 0.0, "prompt_tokens": 0, "completion_tokens": 0,
               "reply": "", "thoughts": "", "flags": [], "move_x": float("nan"), "move_y": float("nan"),
               "requested_step": float("nan"), "clipped": False, "clamped": False, "fallback": False,
               "backend_errors": 0}
        for _ in range(self.max_retries + 1):
            self.model_calls += 1
            rec["attempts"] += 1
            try:
                comp = self.backend.complete(msgs, json_mode=True, seed=self.seed + self.model_calls - 1)
            except BackendError as e:
                rec["errors"].append(f"backend: {e}")
                rec["backend_errors"] += 1
                log.warning("LLM backend failed (attempt %d of %d): %s", rec["attempts"], self.max_retries + 1, e)
                continue
            rec["latency_s"] += comp.latency_s
            rec["prompt_tokens"] += max(comp.prompt_tokens, 0)
            rec["completion_tokens"] += max(comp.completion_tokens, 0)
            rec["reply"], rec["model"] = comp.text, comp.model or self.backend.name
            try:
                move = parse_reply(comp.text)
                dest, info = apply_step_limit(prey_xy, move, self.max_step, self.step_rule)
            except ReplyError as e:
                rec["errors"].append(str(e))
                msgs = msgs + [{"role": "assistant", "content": comp.text},
                               {"role": "user", "content": REPAIR.format(error=e)}]
                continue
            rec.update(thoughts=move.thoughts, flags=move.flags, move_x=move.x, move_y=move.y, **info)
            rec["action"] = (dest[0], dest[1], 0.0)
            break
        else:
            rec["fallback"] = True
            rec["action"] = (float(prey_xy[0]), float(prey_xy[1]), 1.0)
            log.warning("no usable reply after %d attempts: staying in place (%s)", rec["attempts"],
                        rec["errors"][-1] if rec["errors"] else "")
        if self.keep_messages:
            rec["messages"] = msgs
        return rec

    # ------------------------------------------------------------------ TensorDict policy
    @torch.no_grad()
    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        n = td.batch_size[0]
        prey = td.get("prey_pose")[:, :2].detach().cpu().double()
        pred = td.get("predator_pose")[:, :2].detach().cpu().double()
        visible = td.get("predator_visible").reshape(n).cpu()
        is_init = td.get("is_init").reshape(n).cpu() if "is_init" in td else torch.zeros(n, dtype=torch.bool)
        actions = torch.zeros(n, 3, dtype=torch.float32)
        for i in range(n):
            if bool(is_init[i]) or i not in self._step:
                self._episode[i] = self._episode.get(i, -1) + 1
                self._step[i], self._last[i] = 0, None
            t0 = time.perf_counter()
            px, py = prey[i].tolist()
            rec = self.decide((px, py), pred[i].tolist(), bool(visible[i]), self._last[i], self._step[i] == 0)
            rec.update(call=self.calls, env_index=i, episode=self._episode[i], step=self._step[i], prey_x=px,
                       prey_y=py, predator_visible=bool(visible[i]),
                       predator_x=float(pred[i, 0]) if visible[i] else float("nan"),
                       predator_y=float(pred[i, 1]) if visible[i] else float("nan"),
                       step_time_s=time.perf_counter() - t0)
            self.records.append(rec)
            actions[i] = torch.tensor(rec["action"])
            self._last[i] = None if rec["fallback"] else rec["action"][:2]
            self._step[i] += 1
        self.calls += 1
        td.set("action", actions.to(td.device if td.device is not None else self.device))
        return td

    # ------------------------------------------------------------------ summary
    def stats(self) -> dict:
        """Per-step and per-call averages over :attr:`records`: parse-failure rate (unusable replies / model
        calls), fallback rate (steps with no usable reply), paper-format share (usable replies in exactly the
        paper's format, no :class:`~llm_agent.prompt.Move` flags), clipped share, latency (s), tokens."""
        recs = self.records
        if not recs:
            return {"steps": 0, "model_calls": 0}
        calls = sum(r["attempts"] for r in recs)
        backend_errors = sum(r["backend_errors"] for r in recs)
        failures = sum(len(r["errors"]) for r in recs) - backend_errors
        ok = [r for r in recs if not r["fallback"]]
        return {
            "steps": len(recs), "model_calls": calls, "parse_failures": failures, "backend_errors": backend_errors,
            "parse_failure_rate": failures / calls, "fallback_rate": (len(recs) - len(ok)) / len(recs),
            "paper_format_share": sum(not r["flags"] for r in ok) / max(len(ok), 1),
            "clipped_share": sum(r["clipped"] for r in ok) / max(len(ok), 1),
            "no_thoughts_share": sum("no_thoughts" in r["flags"] for r in ok) / max(len(ok), 1),
            "latency_s_per_call": sum(r["latency_s"] for r in recs) / calls,
            "latency_s_per_step": sum(r["step_time_s"] for r in recs) / len(recs),
            "prompt_tokens_per_call": sum(r["prompt_tokens"] for r in recs) / calls,
            "completion_tokens_per_call": sum(r["completion_tokens"] for r in recs) / calls,
        }
