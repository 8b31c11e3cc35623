"""Run the paper's LLM agent for K episodes (Hydra app).

    python -m llm_agent                                  # SmolLM2-135M-Instruct, offline (backend=local)
    python -m llm_agent backend=openai backend.model=gpt-4o   # needs OPENAI_API_KEY
    python -m llm_agent backend=fake episodes=4          # deterministic stand-in, seconds

Writes to the run directory (``outputs/llm_agent/<backend>/<time>/``):

* ``rollouts.traj.pt`` — the episodes in the shared trajectory format (``source="llm"``; read by
  ``python -m analysis.analyze``);
* ``steps.csv`` — one row per step of the recorded episodes: state, the model's reply and thoughts, the move, the
  executed action, attempts, errors, latency (s), token counts, then the transition (reward, puffed, goal, done,
  next prey position);
* ``summary.json`` — success / goal / puffs / length per episode (:mod:`analysis.metrics` definitions) and the
  model statistics (parse-failure rate, fallbacks, latency, tokens);
* ``episode.gif`` (the arena, as elsewhere in the project) and ``llm_view.gif`` (the picture the model is shown,
  captioned with its thoughts) of the first episode.

Nothing finished is lost to a crash: ``steps.csv`` gets each row as its step ends (re-sorted by episode at the
end) and ``rollouts.traj.pt`` is rewritten after each finished episode. A failing model or endpoint does not
end the run: the step falls back to staying in place, with the error in its row. The OpenAI key comes from
``OPENAI_API_KEY`` (or the variable ``backend.api_key_env`` names), never from the command line, and every text the
app writes or prints (rows, summary, log, console, errors) passes one :class:`~llm_agent.scrub.Scrubber`.
"""
from __future__ import annotations

import csv
import logging
import math
import os
import pathlib
import sys
import time
import traceback

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

import analysis.stored  # noqa: F401  (registers the launch_id resolver of the output directory)
from analysis.jsonio import write_json
from cellworld.listing import describe_dir
from training.configs import CONF, register_tree
from training.targets import check_targets

from .scrub import Scrubber, check_config_keys, refuse_key_on_command_line, scrub_files

register_tree(CONF, ("env", "backend"))  # the schemas conf/llm_agent.yaml merges under its choices (signatures)

os.environ.setdefault("RL_WARNINGS", "0")
log = logging.getLogger(__name__)

#: columns of steps.csv, in order
STEP_COLUMNS = ("episode", "step", "env_index", "call", "prey_x", "prey_y", "predator_visible", "predator_x",
                "predator_y", "move_x", "move_y", "requested_step", "clipped", "clamped", "action_x", "action_y",
                "action_wait", "fallback", "attempts", "errors", "flags", "thoughts", "latency_s", "prompt_tokens",
                "completion_tokens", "model", "reward", "puffed", "goal_reached", "done", "next_prey_x",
                "next_prey_y", "reply")


def step_row(r: dict, episode: int, t: int, nxt, i: int) -> dict:
    """One steps.csv row: policy record ``r`` of step ``t`` of ``episode``, with the transition of env ``i`` in
    ``nxt`` (a TensorDict or mapping with ``reward``, ``puffed``, ``goal_reached``, ``done`` [N, ...] and
    ``prey_pose`` [N, 3])."""
    ax, ay, aw = r["action"]
    return {
        **{k: r[k] for k in ("env_index", "call", "prey_x", "prey_y", "predator_visible", "predator_x",
                             "predator_y", "move_x", "move_y", "requested_step", "clipped", "clamped",
                             "fallback", "attempts", "thoughts", "latency_s", "prompt_tokens",
                             "completion_tokens", "reply")},
        "episode": episode, "step": t, "action_x": ax, "action_y": ay, "action_wait": aw,
        "errors": " | ".join(r["errors"]), "flags": " ".join(r["flags"]), "model": r.get("model", ""),
        "reward": float(nxt["reward"][i]), "puffed": bool(nxt["puffed"][i]),
        "goal_reached": bool(nxt["goal_reached"][i]), "done": bool(nxt["done"][i]),
        "next_prey_x": float(nxt["prey_pose"][i][0]), "next_prey_y": float(nxt["prey_pose"][i][1])}


def step_rows(traj, records: list[dict]) -> list[dict]:
    """Join the policy's step records with the recorded transitions: one row per step of each episode.

    Record ``call = start_step + t`` of env ``env_index`` is step ``t`` of the episode that started at
    ``start_step`` on that env (``record_episodes`` calls the policy once per batched step)."""
    by_key = {(r["call"], r["env_index"]): r for r in records}
    rows = []
    for e, info in enumerate(traj.meta["episodes"]):
        s0, i = int(info["start_step"]), int(info["env_index"])
        for t in range(int(traj.length[e])):
            r = by_key.get((s0 + t, i))
            if r is None:
                raise KeyError(f"no policy record for episode {e} step {t} (call {s0 + t}, env {i})")
            nxt = {k: traj[k][e, t + 1].unsqueeze(0) for k in ("reward", "puffed", "goal_reached", "done",
                                                                 "prey_pose")}
            rows.append(step_row(r, int(traj["episode_id"][e]), t, nxt, 0))
    return rows


def _csv_value(v):
    return round(v, 5) if isinstance(v, float) and math.isfinite(v) else v


def write_csv(rows: list[dict], path) -> None:
    """Write ``rows`` to ``path`` (atomically: a crash leaves the previous file; rows scrubbed by the caller)."""
    tmp = pathlib.Path(str(path) + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(STEP_COLUMNS))
        w.writeheader()
        for row in rows:
            w.writerow({k: _csv_value(v) for k, v in row.items()})
    os.replace(tmp, path)


class StepWriter:
    """Appends steps.csv rows as the steps happen (flushed each step), so a crash loses at most the current one."""

    def __init__(self, path):
        self.file = open(path, "w", newline="")
        self.csv = csv.DictWriter(self.file, fieldnames=list(STEP_COLUMNS))
        self.csv.writeheader()

    def write(self, rows: list[dict]) -> None:
        for row in rows:
            self.csv.writerow({k: _csv_value(v) for k, v in row.items()})
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def episode_summary(traj) -> dict:
    """Goal, success (goal with no puff), puffs and length of each episode and their means."""
    from analysis import metrics

    goal, surv = metrics.reached_goal(traj), metrics.success(traj)
    puffs, length = metrics.puff_count(traj), traj.length
    per = [{"goal": bool(goal[e]), "success": bool(surv[e]), "puffs": int(puffs[e]), "length": int(length[e])}
           for e in range(len(traj))]
    return {"episodes": len(traj), "success_rate": surv.float().mean().item(), "goal_rate": goal.float().mean().item(),
            "puffs_per_episode": puffs.float().mean().item(), "mean_length": length.float().mean().item(),
            "per_episode": per}


#: the most characters of a reply's thoughts a caption looks at: three lines of a 512-pixel frame hold ~250
CAPTION_CHARS = 400


def caption_lines(draw, text: str, font, width: float, max_lines: int = 3) -> list[str]:
    """``text`` wrapped into at most ``max_lines`` lines of at most ``width`` pixels (a word wider than a line is
    cut), the last ending in "..." when some is left out. Only the first :data:`CAPTION_CHARS` characters are
    read: a reply of megabytes (one "word" of 8 MB is more than Pillow draws) costs what a short one does."""
    cut, lines = len(text) > CAPTION_CHARS, [""]
    for w in text[:CAPTION_CHARS].split():
        trial = (lines[-1] + " " + w).strip()
        if draw.textlength(trial, font=font) <= width:
            lines[-1] = trial
            continue
        if lines[-1]:
            lines.append("")
        for ch in w:  # a word that does not fit the line: on the next, cut character by character if need be
            if lines[-1] and draw.textlength(lines[-1] + ch, font=font) > width:
                lines.append("")
            lines[-1] += ch
        if len(lines) > max_lines:
            break
    if len(lines) > max_lines or cut:
        lines = lines[:max_lines]
        lines[-1] = lines[-1][:-3] + "..."
    return lines


def llm_view_frames(world, traj, rows: list[dict], episode: int, size: int = 512, puff_radius: float = 0.1):
    """The pictures the model is shown at each step of ``episode`` (re-drawn from the recorded poses), each with
    the step number and the model's thoughts (or the fallback) written underneath."""
    from PIL import Image, ImageDraw

    from .scene import _font, render_scene

    steps = [r for r in rows if r["episode"] == episode]
    prey, pred = traj["prey_pose"][episode], traj["predator_pose"][episode]
    vis = traj["predator_visible"][episode]
    font = _font(max(10, size // 40))
    frames = []
    for t in range(int(traj.length[episode]) + 1):
        scene = render_scene(world, prey[t, :2].tolist(), pred[t, :2].tolist(), bool(vis[t]), size=size,
                             puff_radius=puff_radius)
        canvas = Image.new("RGB", (size, size + size // 8), (255, 255, 255))
        canvas.paste(Image.fromarray(scene), (0, 0))
        if t < len(steps):
            r = steps[t]
            note = "no usable reply: stay" if r["fallback"] else (r["thoughts"] or "(no thoughts)")
            text = f"step {t}: ({r['action_x']:.2f}, {r['action_y']:.2f}) {note}"
        else:
            text = f"step {t}: end of episode"
        d = ImageDraw.Draw(canvas)
        lines = caption_lines(d, text, font, size - 16)
        d.multiline_text((8, size + 4), "\n".join(lines), fill=(0, 0, 0), font=font)
        frames.append(np.asarray(canvas))
    return frames


def run(cfg: DictConfig, out_dir, scrub: Scrubber | None = None) -> dict:
    """The whole job; every row, summary and caption passes ``scrub`` (default: the key of the backend's
    ``api_key_env`` and ``OPENAI_API_KEY``)."""
    from cellworld.render import write_video
    from cellworld.trajectory import Trajectories, record_episodes
    from . import LLMPolicy, make_backend

    from training.evaluate import _replay_frames

    check_config_keys(OmegaConf.to_container(cfg, resolve=True), "the llm_agent config")  # before any file
    torch.set_num_threads(int(cfg.num_threads))
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    env_opts = OmegaConf.to_container(cfg.env, resolve=True)
    if env_opts.get("action") != "continuous" or not env_opts.get("wait_action", True):
        raise ValueError("the LLM agent acts with continuous (x, y, wait) actions: keep env.action=continuous and "
                         "env.wait_action=true")
    check_targets(env_opts, "env")
    env = instantiate(cfg.env, num_envs=int(cfg.num_envs), device=cfg.device)  # env._target_: BotEvadeEnv
    backend_cfg = OmegaConf.to_container(cfg.backend, resolve=True)
    scrub = scrub or Scrubber.from_env(backend_cfg.get("api_key_env"))
    t0 = time.perf_counter()
    backend = make_backend(backend_cfg, device=cfg.device)
    load_s = time.perf_counter() - t0
    a = cfg.agent
    policy = LLMPolicy(backend, env.world, vision=a.vision, max_step=a.max_step, step_rule=a.step_rule,
                       max_retries=a.max_retries, image_size=a.image_size, text_obstacles=a.text_obstacles,
                       puff_radius=env.config.capture_radius, goal=tuple(env.engine.goal.tolist()),
                       goal_radius=env.config.goal_radius, seed=int(cfg.seed), device=cfg.device)
    finished: list = []

    def on_step(k, steps, nxt):
        recs = {r["env_index"]: r for r in policy.records[-env.num_envs:]}  # this call's records
        writer.write([scrub(step_row(recs[i], eid, t, nxt, i)) for i, eid, t in steps])

    def on_episode(episode):
        finished.append(episode)
        finished.sort(key=lambda e: int(e["episode_id"][0]))
        Trajectories.cat(finished).save(out / "rollouts.traj.pt")

    writer = StepWriter(out / "steps.csv")
    t0 = time.perf_counter()
    try:
        traj = record_episodes(env, policy, int(cfg.episodes), seed=int(cfg.seed), condition=f"llm-{backend.name}",
                               source="llm", progress=bool(cfg.progress), on_step=on_step, on_episode=on_episode,
                               notes=f"LLM agent, backend {backend_cfg['_target_']} ({backend.name}), "
                                     f"{'picture' if policy.vision else 'text scene'}")
    finally:
        writer.close()
    rollout_s = time.perf_counter() - t0
    traj.meta.update(llm={"backend": backend_cfg["_target_"], "model": backend.name, "vision": policy.vision,
                          "max_step": policy.max_step, "step_rule": policy.step_rule,
                          "max_retries": policy.max_retries})
    traj.save(out / "rollouts.traj.pt")
    rows = scrub(step_rows(traj, policy.records))
    write_csv(rows, out / "steps.csv")  # the same rows, in episode order
    summary = {**episode_summary(traj), "backend": backend_cfg["_target_"], "model": backend.name,
               "vision": policy.vision, "seed": int(cfg.seed), "max_steps": int(env.config.max_steps),
               "model_load_s": load_s, "rollout_s": rollout_s, **policy.stats(),
               "recorded_steps": len(rows), "all_policy_steps": len(policy.records),
               "num_threads": torch.get_num_threads()}
    summary = scrub(summary)
    write_json(out / "summary.json", summary)
    if cfg.gif:
        write_video(_replay_frames(env.world, traj, 0), out / "episode.gif", fps=4)
        write_video(llm_view_frames(env.world, traj, rows, 0, puff_radius=env.config.capture_radius),
                    out / "llm_view.gif", fps=2)
    backend.close()
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="llm_agent")
def main(cfg: DictConfig) -> None:
    scrub = Scrubber.from_env(cfg.backend.get("api_key_env"))
    scrub.install()                             # Hydra's console and run.log handlers
    hc = HydraConfig.get()
    out = hc.runtime.output_dir
    written = [out] + ([pathlib.Path(hc.sweep.dir) / "multirun.yaml"] if hc.mode == RunMode.MULTIRUN else [])
    s, code = None, 0
    try:
        s = run(cfg, out, scrub)
    except Exception:  # noqa: BLE001: the traceback is printed, scrubbed, instead of by Hydra
        print(scrub(traceback.format_exc()), file=sys.stderr, flush=True)
        code = 1
    finally:
        leaks = scrub_files(written, scrub)     # the last word: no file of the run keeps the key
        for line in leaks:
            print(f"error: {line} (a way in that no check caught: please report it)", file=sys.stderr, flush=True)
    if code or leaks:
        sys.exit(1)
    print(scrub(f"{s['episodes']} episodes of the LLM agent ({s['backend'].rsplit('.', 1)[-1]}: {s['model']}): success "
                f"{s['success_rate']:.2f}, goal {s['goal_rate']:.2f}, puffs/episode {s['puffs_per_episode']:.1f}, "
                f"length {s['mean_length']:.1f}; {s['model_calls']} model calls, parse failures "
                f"{s['parse_failure_rate']:.1%}, fallbacks {s['fallback_rate']:.1%}, {s['latency_s_per_step']:.2f} "
                f"s/step"))
    print(scrub(describe_dir(out)))


if __name__ == "__main__":
    from analysis.stored import check_arguments

    check_arguments(sys.argv[1:])               # before Hydra parses them
    refuse_key_on_command_line()                # before Hydra, which prints overrides
    main()
