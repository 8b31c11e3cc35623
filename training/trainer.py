"""``Trainer``: the training loop — collect from N batched envs, update, evaluate, log, checkpoint, resume.

Schedule (env steps = transitions summed over the N envs):

1. ``seed_steps`` steps with uniformly random actions (default max(1000, 5·episode length), as TD-MPC2);
2. once the seed steps are in the buffer, ``pretrain_updates`` updates at once (default = seed_steps);
3. then ``utd_ratio`` updates per env step (fractional ratios accumulate), acting with the agent's policy;
4. every ``eval.every`` env steps: ``eval.episodes`` episodes on a separate eval env (same options, but
   ``episode_mode=terminate`` so an episode ends at the goal), without exploration noise; logged to eval.csv;
5. every ``checkpoint.every`` env steps and at the end: ``checkpoint.pt`` in the run directory with everything
   needed to continue exactly — model, optimisers, replay buffer, writer, env and planner state, all generators,
   counters. Starting again with the same run directory resumes from it.

At the end the last evaluation's episodes are saved as ``rollouts.traj.pt`` (the analysis format).

Offline agents (``agent=bc|cql|iql``) skip collection: the replay buffer holds the ``data`` transitions, a "step"
is one update (``total_steps``, ``eval.every`` and ``checkpoint.every`` count updates) and evaluation runs in the
arena like for any agent. Third-party code that draws from torch's global generator (torchrl's losses and
samplers) is seeded with ``seed`` at start-up and its state is checkpointed.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import time

import torch
from tensordict import TensorDict
from tqdm import tqdm

from analysis import metrics
from cellworld.trajectory import record_episodes

from .checkpoint import load_checkpoint, save_checkpoint
from .logger import RunLogger
from .segment_writer import SegmentWriter
from .setup import base_env, default_device, make_agent, make_buffer, make_dataset, make_env, validate

CHECKPOINT = "checkpoint.pt"


def episode_stats(traj) -> dict[str, float]:
    """Success (goal without a puff), goal rate, puffs and return per episode, steps to the goal (definitions:
    :mod:`analysis.metrics`)."""
    goal_steps = metrics.episode_length(traj)
    return {"success": metrics.survival(traj).float().mean().item(),
            "goal_rate": metrics.success(traj).float().mean().item(),
            "puffs": metrics.puff_count(traj).mean().item(),
            "return": (traj["reward"] * traj.mask).sum(1).mean().item(),
            "steps_to_goal": goal_steps.nanmean().item(),
            "length": traj.length.float().mean().item()}


class Trainer:
    def __init__(self, cfg: dict, run_dir):
        validate(cfg)
        self.cfg = cfg
        self.dir = pathlib.Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(int(cfg["num_threads"]))
        self.device = default_device(cfg["device"])
        seed = int(cfg["seed"])
        torch.manual_seed(seed)
        self.eval_env = make_env(cfg["env"], int(cfg["eval"]["num_envs"]), self.device, cfg["intrinsic"],
                                 episode_mode="terminate")
        self.agent = make_agent(cfg, self.eval_env, self.device)
        self.offline = bool(self.agent.offline)
        if self.offline:
            data = make_dataset(cfg, self.device)
            self.rb = make_buffer({**cfg, "buffer_capacity": data.shape[0]}, self.agent.slice_len, self.device)
            self.rb.extend(data)
            self.env, self.n, self.writer = None, 1, None
        else:
            self.env = make_env(cfg["env"], int(cfg["num_envs"]), self.device, cfg["intrinsic"])
            self.rb = make_buffer(cfg, self.agent.slice_len, self.device)
            self.n = base_env(self.env).num_envs
            self.writer = SegmentWriter(self.n, int(cfg["segment_len"]), self.rb, self.device)
        ep_len = int(cfg["env"]["max_steps"])
        self.seed_steps = int(cfg["seed_steps"]) if cfg.get("seed_steps") is not None else max(1000, 5 * ep_len)
        self.pretrain_updates = (int(cfg["pretrain_updates"]) if cfg.get("pretrain_updates") is not None
                                 else self.seed_steps)
        self.action_gen = torch.Generator(device=self.device).manual_seed(seed)
        if self.offline:  # no collection: pretraining and random steps do not apply
            self.seed_steps, self.pretrain_updates, self.td = 0, 0, None
        else:
            self.env.set_seed(seed)
            self.td = self.env.reset()
        self.is_init = torch.ones(self.n, 1, dtype=torch.bool, device=self.device)
        self.counters = {"step": 0, "updates": 0, "pretrained": False, "update_credit": 0.0, "episodes": 0,
                         "evals": 0, "wall_s": 0.0}
        self.last_eval: dict = {}
        self.last_train: dict = {}

    # ------------------------------------------------------------------ checkpoint
    @property
    def checkpoint_path(self) -> pathlib.Path:
        return self.dir / CHECKPOINT

    def save(self) -> None:
        online = not self.offline
        env = base_env(self.env) if online else None
        state = {"counters": dict(self.counters), "agent": self.agent.state_dict(), "rb": self.rb.state_dict(),
                 "writer": self.writer.state_dict() if online else None,
                 "env": env.state_dict() if online else None,
                 "env_transform": self.env.transform.state_dict() if env is not self.env else None,
                 "td": self.td.to_dict() if online else None, "is_init": self.is_init,
                 "action_gen": self.action_gen.get_state(), "torch_rng": torch.get_rng_state(),
                 "last_eval": self.last_eval, "config": self.cfg}
        save_checkpoint(self.checkpoint_path, state)  # atomic; refuses anything but tensors and plain containers

    def load(self) -> None:
        state = load_checkpoint(self.checkpoint_path, map_location=self.device)
        self.counters.update(state["counters"])  # in place: run() holds a reference
        self.agent.load_state_dict(state["agent"])
        self.rb.load_state_dict(state["rb"])
        if not self.offline:
            self.writer.load_state_dict(state["writer"])
            env = base_env(self.env)
            env.load_state_dict(state["env"])
            if state["env_transform"] is not None:
                self.env.transform.load_state_dict(state["env_transform"])
            self.td = TensorDict(state["td"], batch_size=[self.n], device=self.device)
        self.is_init = state["is_init"]
        self.action_gen.set_state(state["action_gen"])
        torch.set_rng_state(state["torch_rng"])
        self.last_eval = state["last_eval"]

    # ------------------------------------------------------------------ loop parts
    def collect(self) -> None:
        """One batched env step (N transitions) into the replay buffer."""
        td = self.td
        td.set("is_init", self.is_init)
        if self.counters["step"] < self.seed_steps:
            td.set("action", self._random_actions())
        else:
            self.agent.act(td, explore=True)
        out, self.td = self.env.step_and_maybe_reset(td)
        self.writer.add(out)
        done = out.get(("next", "done")).reshape(self.n, 1)
        self.counters["episodes"] += int(done.sum())
        self.is_init = done.clone()
        self.counters["step"] += self.n

    def _random_actions(self) -> torch.Tensor:
        """Uniform actions for the seed steps: free-cell indices (discrete) or points of the action box."""
        spec, g = self.env.action_spec, self.action_gen
        if spec.dtype == torch.int64:
            return torch.randint(spec.space.n, spec.shape, generator=g, device=self.device)
        low, high = spec.space.low, spec.space.high
        return low + (high - low) * torch.rand(low.shape, generator=g, device=self.device)

    def _update(self) -> dict:
        h = self.agent.slice_len
        batch, info = self.rb.sample(return_info=True)
        batch = batch.reshape(-1, h) if h > 1 else batch  # [B, H] windows; [B] transitions for H = 1
        metrics, td_error = self.agent.update(batch)
        if self.cfg["buffer"]["kind"] == "per":
            self.rb.update_priority(batch.get("index").reshape(-1, h)[:, 0], td_error.detach())
        if "negative_share" in info:
            metrics["negative_share"] = float(info["negative_share"])
        self.counters["updates"] += 1
        return metrics

    def update(self) -> None:
        c = self.counters
        if c["step"] < self.seed_steps or len(self.rb) < self.agent.slice_len * 2:
            return
        if not c["pretrained"]:
            for _ in tqdm(range(self.pretrain_updates), desc="pretraining", leave=False,
                          disable=not self.cfg["progress"]):
                self.last_train = self._update()
            c["pretrained"] = True
            return
        c["update_credit"] += float(self.cfg["utd_ratio"]) * self.n
        n_updates = math.floor(c["update_credit"])
        c["update_credit"] -= n_updates
        for _ in range(n_updates):
            self.last_train = self._update()

    @torch.no_grad()
    def rollouts(self, episodes: int, mpc: bool, seed: int):
        """Episodes of the current agent on the eval env (no exploration), in the shared trajectory format."""
        with self.agent.eval_policy(mpc=bool(mpc)) as policy:
            return record_episodes(self.eval_env, policy, episodes, seed=seed,
                                   condition=self.cfg.get("experiment_name"), source="agent")

    def evaluate(self) -> dict:
        ev = self.cfg["eval"]
        t0 = time.perf_counter()
        traj = self.rollouts(int(ev["episodes"]), bool(ev["mpc"]), int(ev["seed"]))
        stats = episode_stats(traj)
        stats["eval_s"] = time.perf_counter() - t0
        stats["wall_s"] = self.counters["wall_s"]
        stats["updates"] = self.counters["updates"]
        stats["step"] = self.counters["step"]
        self.counters["evals"] += 1
        self.last_eval = stats
        self.logger.log("eval", self.counters["step"], stats)
        return stats, traj

    # ------------------------------------------------------------------ main
    def run(self) -> dict:
        cfg, c = self.cfg, self.counters
        resumed = self.checkpoint_path.exists()
        if resumed:
            self.load()
        self.logger = RunLogger(self.dir, wandb=cfg["logger"].get("wandb"), config=cfg,
                                resume_step=c["step"] if resumed else None)
        total, every_eval = int(cfg["total_steps"]), int(cfg["eval"]["every"])
        every_ckpt, every_log = int(cfg["checkpoint"]["every"]), int(cfg["log_every"])
        bar = tqdm(total=total, initial=c["step"], desc=cfg.get("experiment_name") or "train",
                   unit="update" if self.offline else "step",
                   disable=not cfg["progress"], mininterval=2.0, dynamic_ncols=True)
        t_last = time.perf_counter()
        next_eval = (c["step"] // every_eval + 1) * every_eval
        next_ckpt = (c["step"] // every_ckpt + 1) * every_ckpt
        next_log = (c["step"] // every_log + 1) * every_log
        traj = None
        try:
            time_limit = cfg.get("time_limit_s")
            while c["step"] < total:
                if time_limit is not None and c["wall_s"] >= float(time_limit):
                    total = c["step"]  # stop cleanly: final evaluation and checkpoint below
                    break
                if self.offline:
                    self.last_train = self._update()
                    c["step"] += 1
                else:
                    self.collect()
                    self.update()
                now = time.perf_counter()
                c["wall_s"] += now - t_last
                t_last = now
                bar.update(self.n)
                if c["step"] >= next_log:
                    next_log += every_log
                    if self.last_train:
                        self.logger.log("train", c["step"], {**self.last_train, "updates": c["updates"],
                                                             "episodes": c["episodes"], "wall_s": c["wall_s"]})
                if c["step"] >= next_eval or c["step"] >= total:
                    next_eval += every_eval
                    stats, traj = self.evaluate()
                    t_last = time.perf_counter()  # evaluation time is not training time
                    bar.set_postfix(success=f"{stats['success']:.2f}", puffs=f"{stats['puffs']:.2f}",
                                    loss=f"{self.last_train.get('loss_model', self.last_train.get('loss_total', float('nan'))):.3f}",
                                    upd=c["updates"])
                if c["step"] >= next_ckpt or c["step"] >= total:
                    next_ckpt += every_ckpt
                    self.save()
        finally:
            bar.close()
        if traj is None or self.last_eval.get("step") != c["step"]:  # stopped early or resumed a finished run
            _, traj = self.evaluate()
            self.save()
        traj.meta.update(seed=int(cfg["seed"]), notes=f"final evaluation after {c['step']} env steps")
        traj.save(self.dir / "rollouts.traj.pt")
        summary = {"step": c["step"], "updates": c["updates"], "episodes": c["episodes"], "offline": self.offline,
                   "wall_s": round(c["wall_s"], 2), **{f"eval_{k}": v for k, v in self.last_eval.items()}}
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=2))
        self.logger.close()
        return summary
