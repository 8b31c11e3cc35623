"""``Trainer``: the training loop — collect from N batched envs, update, evaluate, log, checkpoint, resume.

Schedule (env steps = transitions summed over the N envs):

1. ``seed_steps`` steps with uniformly random actions (default max(1000, 5·episode length), as TD-MPC2);
2. once the seed steps are in the buffer, ``pretrain_updates`` updates at once (default = seed_steps);
3. then ``utd_ratio`` updates per env step (fractional ratios accumulate), acting with the agent's policy;
4. every ``eval.every`` env steps (and at the last step) a **validation pass**: ``eval.validation_episodes``
   episodes on a separate eval env (same options, but ``episode_mode=terminate`` so an episode ends at the goal)
   from ``eval.validation_seed``, without exploration noise; logged to eval.csv (the learning curve, drawn into
   ``learning_curve.png`` after a pass every :attr:`Trainer.curve_every_s` at most, on a stop and, with the reported
   evaluation, at the end) and used to select the best checkpoint;
5. every ``checkpoint.every`` env steps, at the end, and on SIGINT / SIGTERM / SIGHUP (and submitit's preemption
   signal; the save comes before any output, so a closed pipe or terminal cannot lose it):
   ``checkpoint.pt`` in the run directory with everything needed to continue exactly — model, optimisers, replay
   buffer, writer, env and planner state, all generators, counters. Starting again with the same run directory
   resumes from it (CSV rows after the checkpoint's step are dropped, so no step appears twice); a directory
   without a checkpoint starts from scratch (leftover logs removed); a finished run (``summary.json`` with
   ``"finished": true``) is left untouched.

6. at the end, the **reported evaluation**: ``eval.episodes`` episodes from ``eval.seed`` (held out from the
   selection) of the last agent → ``rollouts.traj.pt`` and ``summary.json`` (``eval_*``), and of the best
   checkpoint → ``rollouts_best.traj.pt`` (``best_*``; the same episodes as the last when the best is the last),
   in the compact, lossless trajectory form (the study's store keeps a copy with the predator pose, the prey's
   heading and the action on a fixed grid, which no metric reads: :data:`cellworld.trajectory_codec.APPROXIMATE_ROLLOUT`).

Why two kinds of evaluation: a full MPC evaluation of an untrained agent runs every episode to the step limit and
was half of a run's CPU; the learning curve and the selection need only a few episodes, the reported numbers need
many. The best checkpoint is the validation pass with the best score (success, then goal rate; the paper evaluates
"the best-performing checkpoint (as measured by validation performance)"), its weights in ``best.pt``; reporting it
on other episodes than those that selected it keeps the selection's luck out of the reported number.
``summary.json`` also records the CPU seconds of training (``train_cpu_s``) and of evaluation (``eval_cpu_s``).

Offline agents (``agent=bc|cql|iql``) skip collection: the replay buffer holds the ``data`` transitions, a "step"
is one update (``total_steps``, ``eval.every`` and ``checkpoint.every`` count updates) and evaluation runs in the
arena like for any agent. Third-party code that draws from torch's global generator (torchrl's losses and
samplers) is seeded with ``seed`` at start-up and its state is checkpointed.
"""
from __future__ import annotations

import copy
import json
import math
import os
import pathlib
import shlex
import signal
import sys
import threading
import time

import torch
from tensordict import TensorDict
from tqdm import tqdm

from analysis import metrics
from analysis.jsonio import write_json
from cellworld.trajectory import record_episodes

from modules.hardware import hardware, kind

from .checkpoint import check_fits, load_checkpoint, mismatch, save_checkpoint
from .console import STOP_SIGNALS, say
from .logger import RunLogger
from .progress import EvaluationProgress, TrainingProgress
from .schedule import Schedule
from .segment_writer import SegmentWriter
from .setup import (base_env, build, check_run, default_device, make_agent, make_buffer, make_dataset, make_env,
                    make_intrinsic)

CHECKPOINT = "checkpoint.pt"
BEST = "best.pt"
CURVE = "learning_curve.png"
#: what a fresh start removes
OUTPUTS = ("train.csv", "eval.csv", "summary.json", "rollouts.traj.pt", "rollouts_best.traj.pt", BEST, CURVE)


def resume_command(run_dir) -> str:
    return f"python -m training.train {shlex.quote(f'hydra.run.dir={run_dir}')}"


class RunInterrupted(Exception):
    """Training stopped by a signal, after writing its checkpoint or (``during`` pretraining or an evaluation,
    whose state cannot be checkpointed halfway) leaving the previous one; the message gives the command that
    resumes."""

    def __init__(self, signum: int, step: int, run_dir, during: str | None = None):
        self.signum, self.step, self.run_dir = int(signum), int(step), run_dir
        name = signal.Signals(signum).name
        if during is None:
            what = f"at step {step}: checkpoint saved in {run_dir}"
        else:
            kept = f"the last one, at step {step}, is kept" if step else "none yet: the run starts afresh"
            what = f"during {during}: no new checkpoint ({kept})"
        super().__init__(f"stopped by {name} {what}; resume with: {resume_command(run_dir)}")


class _Abandoned(Exception):
    """A stop signal arrived in the middle of pretraining or an evaluation (its name)."""


def planned_updates(cfg: dict, num_envs: int, seed_steps: int, pretrain_updates: int) -> int:
    """The number of updates an uninterrupted run makes (the loop's schedule, replayed on counters only)."""
    total, n, ratio = int(cfg["total_steps"]), int(num_envs), float(cfg["utd_ratio"])
    step, credit, updates, pretrained = 0, 0.0, 0, False
    while step < total:
        step += n
        if step < seed_steps:
            continue
        if not pretrained:
            updates, pretrained = updates + pretrain_updates, True
            continue
        credit += ratio * n
        k = math.floor(credit)
        credit -= k
        updates += k
    return updates


def eval_num_envs(ev: dict) -> int:
    """Envs of the eval env: ``eval.num_envs``, or (null) one per evaluation episode."""
    return int(ev["episodes"] if ev.get("num_envs") is None else ev["num_envs"])


def episode_stats(traj) -> dict[str, float]:
    """Success (goal without a puff), goal rate, puffs and return per episode, steps to the goal (definitions:
    :mod:`analysis.metrics`)."""
    goal_steps = metrics.episode_length(traj)
    return {"success": metrics.success(traj).float().mean().item(),
            "goal_rate": metrics.reached_goal(traj).float().mean().item(),
            "puffs": metrics.puff_count(traj).mean().item(),
            "return": (traj["reward"] * traj.mask).sum(1).mean().item(),
            "steps_to_goal": goal_steps.nanmean().item(),
            "median_steps_to_goal": goal_steps.nanmedian().item(),
            "length": traj.length.float().mean().item()}


class Trainer:
    def __init__(self, cfg: dict, run_dir):
        check_run(cfg)
        self.cfg = cfg
        self.dir = pathlib.Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(int(cfg["num_threads"]))
        self.device = default_device(cfg["device"])
        seed = int(cfg["seed"])
        torch.manual_seed(seed)
        self.intrinsic = make_intrinsic(cfg)   # one reward for the envs, the agent, the buffer and the writer
        self.eval_env = make_env(cfg["env"], eval_num_envs(cfg["eval"]), self.device, self.intrinsic,
                                 episode_mode="terminate")
        self.agent = make_agent(cfg, self.eval_env, self.device, self.intrinsic)
        self.offline = bool(self.agent.offline)
        ep_len = int(cfg["env"]["max_steps"])
        self.seed_steps = int(cfg["seed_steps"]) if cfg.get("seed_steps") is not None else max(1000, 5 * ep_len)
        self.pretrain_updates = (int(cfg["pretrain_updates"]) if cfg.get("pretrain_updates") is not None
                                 else self.seed_steps)
        self.action_gen = torch.Generator(device=self.device).manual_seed(seed)
        if self.offline:  # no collection: pretraining and random steps do not apply
            self.seed_steps, self.pretrain_updates, self.td = 0, 0, None
            data = make_dataset(cfg, self.device)
            self.rb = make_buffer(cfg, self.device, self.intrinsic, capacity=data.shape[0])
            self.agent.check_buffer(self.rb)
            self._plan(int(cfg["total_steps"]))
            self.rb.extend(data)
            self.env, self.n, self.writer = None, 1, None
        else:
            self.env = make_env(cfg["env"], int(cfg["num_envs"]), self.device, self.intrinsic)
            self.n = base_env(self.env).num_envs
            self.rb = make_buffer(cfg, self.device, self.intrinsic)
            self.agent.check_buffer(self.rb)
            if not self.agent.slice_len <= int(cfg["segment_len"]) <= int(cfg["buffer_capacity"]):
                raise ValueError(f"bad config: need window ({self.agent.slice_len}) <= segment_len "
                                 f"({cfg['segment_len']}) <= buffer_capacity ({cfg['buffer_capacity']})")
            self._plan(planned_updates(cfg, self.n, self.seed_steps, self.pretrain_updates))
            self.writer = SegmentWriter(self.n, int(cfg["segment_len"]), self.rb, self.device,
                                        extra_keys=self.intrinsic.replay_keys)   # e.g. SMiRL's bonus, per transition
            self.env.set_seed(seed)
            self.td = self.env.reset()
        self.is_init = torch.ones(self.n, 1, dtype=torch.bool, device=self.device)
        self.counters = {"step": 0, "updates": 0, "pretrained": False, "update_credit": 0.0, "episodes": 0,
                         "evals": 0, "wall_s": 0.0,
                         "train_cpu_s": 0.0, "eval_cpu_s": 0.0, "hardware_segments": []}
        self.last_eval: dict = {}
        self.last_train: dict = {}
        self._stop: int | None = None  # the signal that asked the loop to stop
        self._deadline: threading.Timer | None = None
        self.saved_step = 0  # the step of the checkpoint on disk (0: none)
        self._curve_drawn = time.monotonic()  # the run starts: its first drawing after curve_every_s, or at the end

    def _plan(self, updates: int) -> None:
        """Tell a sampler with a schedule (PER's β with ``beta_steps: null``) the run's number of updates."""
        plan = getattr(self.rb.sampler, "plan_updates", None)
        if plan is not None:
            plan(updates)

    # ------------------------------------------------------------------ checkpoint
    @property
    def checkpoint_path(self) -> pathlib.Path:
        return self.dir / CHECKPOINT

    def state(self) -> dict:
        """Everything a checkpoint holds (see the module docstring)."""
        online = not self.offline
        env = base_env(self.env) if online else None
        state = {"counters": dict(self.counters), "agent": self.agent.state_dict(), "rb": self.rb.state_dict(),
                 "writer": self.writer.state_dict() if online else None,
                 "env": env.state_dict() if online else None,
                 "env_transform": self.env.transform.state_dict() if env is not self.env else None,
                 "td": self.td.to_dict() if online else None, "is_init": self.is_init,
                 "action_gen": self.action_gen.get_state(), "torch_rng": torch.get_rng_state(),
                 "last_eval": self.last_eval, "config": self.cfg}
        return state

    def save(self) -> None:
        save_checkpoint(self.checkpoint_path, self.state())  # atomic; refuses anything but tensors, plain containers
        self.saved_step = int(self.counters["step"])

    def load(self) -> None:
        state = load_checkpoint(self.checkpoint_path, map_location=self.device)
        check_fits(self.checkpoint_path, self.state(), state)
        try:
            self._restore(state)
        except (RuntimeError, KeyError, ValueError, TypeError, IndexError) as e:
            raise mismatch(self.checkpoint_path, e) from None

    def _restore(self, state: dict) -> None:
        self.counters.update(state["counters"])  # in place: run() holds a reference
        self.saved_step = int(self.counters["step"])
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
        metrics, _ = self.agent.update(batch)
        self.rb.update_tensordict_priority(batch)  # the |δ| the update left under "td_error"; PER only (else a no-op)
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
                self._check_stop("pretraining")
                self.last_train = self._update()
            c["pretrained"] = True
            return
        c["update_credit"] += float(self.cfg["utd_ratio"]) * self.n
        n_updates = math.floor(c["update_credit"])
        c["update_credit"] -= n_updates
        for _ in range(n_updates):
            self.last_train = self._update()

    @torch.no_grad()
    def rollouts(self, episodes: int, mpc: bool, seed: int, desc: str = "evaluation"):
        """Episodes of the current agent on the eval env (no exploration), in the shared trajectory format; a
        progress bar ``desc`` over its env steps."""
        bar = EvaluationProgress(desc, episodes, base_env(self.eval_env).num_envs, int(self.cfg["env"]["max_steps"]),
                                 disable=not self.cfg["progress"])

        def on_step(*_):
            self._check_stop("an evaluation")
            bar.step()
        try:
            with self.agent.eval_policy(mpc=bool(mpc), seed=seed) as policy:
                return record_episodes(self.eval_env, policy, episodes, seed=seed,
                                       condition=self.cfg.get("experiment_name"), source="agent", on_step=on_step)
        finally:
            bar.close()

    def _timed_rollouts(self, episodes: int, seed: int, desc: str):
        """Rollouts whose wall-clock and CPU seconds are counted as evaluation (``eval_cpu_s``) → (traj, stats)."""
        t0, c0 = time.perf_counter(), time.process_time()
        traj = self.rollouts(episodes, bool(self.cfg["eval"]["mpc"]), seed, desc)
        stats = episode_stats(traj)
        stats["eval_s"] = time.perf_counter() - t0
        self.counters["eval_cpu_s"] += time.process_time() - c0
        return traj, stats

    def validate(self) -> dict:
        """A validation pass: one learning-curve point (eval.csv) and the best-checkpoint selection (``best.pt``)."""
        ev, c = self.cfg["eval"], self.counters
        _, stats = self._timed_rollouts(int(ev["validation_episodes"]), int(ev["validation_seed"]),
                                        f"validation pass at step {c['step']}")
        stats.update(episodes=int(ev["validation_episodes"]), wall_s=c["wall_s"], updates=c["updates"], step=c["step"])
        c["evals"] += 1
        self.last_eval = stats
        self.logger.log("eval", c["step"], stats)
        if time.monotonic() - self._curve_drawn >= self.curve_every_s:
            self.draw_learning_curve()
        score = [stats["success"], stats["goal_rate"]]
        if score > c.get("best_score", [-1.0, -1.0]):   # the best checkpoint by validation score
            c.update(best_score=score, best_step=c["step"])
            save_checkpoint(self.dir / BEST, {"agent": self.agent.state_dict(), "config": self.cfg,
                                              "step": c["step"], "score": score})
        return stats

    #: after a validation pass the learning curve is redrawn when this many seconds have passed since the last
    #: drawing (s of wall-clock; a drawing costs about a second): a long run shows its progress, a short one pays once
    curve_every_s = 300.0

    def draw_learning_curve(self) -> None:
        """``learning_curve.png``: the run's validation passes so far and, once finished, its reported evaluation
        (:mod:`analysis.learning_curve`). A figure that cannot be drawn is reported, never fatal to the run."""
        from analysis.learning_curve import learning_curve_figure

        self._curve_drawn = time.monotonic()
        try:
            learning_curve_figure({f"{self.cfg.get('experiment_name') or 'run'} seed {self.cfg['seed']}": self.dir},
                                  self.dir / CURVE)
        except Exception as e:  # noqa: BLE001  (matplotlib: a missing backend or font must not stop training)
            say(f"note: {CURVE} was not drawn ({type(e).__name__}: {e})")

    def evaluate(self) -> dict:
        """The reported evaluation (``eval.episodes`` from ``eval.seed``) of the last agent and of the best
        checkpoint: ``rollouts.traj.pt``, ``rollouts_best.traj.pt`` → {"last": stats, "best": stats}."""
        ev, c = self.cfg["eval"], self.counters
        episodes, seed = int(ev["episodes"]), int(ev["seed"])
        traj, last = self._timed_rollouts(episodes, seed, "reported evaluation, last agent")
        last.update(step=c["step"], episodes=episodes)
        traj.meta.update(seed=int(self.cfg["seed"]), notes=f"evaluation of the last agent, {c['step']} env steps")
        traj.save(self.dir / "rollouts.traj.pt")
        best_step = int(c.get("best_step", c["step"]))
        if best_step != c["step"] and (self.dir / BEST).exists():
            current = copy.deepcopy(self.agent.state_dict())
            self.agent.load_state_dict(load_checkpoint(self.dir / BEST, map_location=self.device)["agent"])
            try:
                traj, best = self._timed_rollouts(episodes, seed, f"reported evaluation, best checkpoint ({best_step})")
            finally:
                self.agent.load_state_dict(current)
        else:
            best = dict(last)
        traj.meta.update(seed=int(self.cfg["seed"]), notes=f"evaluation of the best checkpoint ({best_step} env "
                                                           "steps, by validation score)")
        traj.save(self.dir / "rollouts_best.traj.pt")
        return {"last": last, "best": {**best, "step": best_step, "episodes": episodes}}

    # ------------------------------------------------------------------ main
    def _summary_path(self) -> pathlib.Path:
        return self.dir / "summary.json"

    def finished_summary(self) -> dict | None:
        """The summary of a run that already finished in this directory, else None."""
        path = self._summary_path()
        if not path.exists():
            return None
        try:
            summary = json.loads(path.read_text())
        except ValueError:
            return None
        return summary if summary.get("finished") else None

    #: after a stop signal the process ends within this many seconds (s), its checkpoint written or abandoned
    stop_deadline_s = 60.0

    def _on_signal(self, signum, frame) -> None:
        if self._stop is None and signum in STOP_SIGNALS:
            self._deadline = threading.Timer(self.stop_deadline_s, self._abandon, (signum,))
            self._deadline.daemon = True
            self._deadline.start()
        self._stop = signum

    def _abandon(self, signum: int) -> None:
        """The deadline passed (a save stuck, e.g.): exit now; the atomic write leaves the previous checkpoint."""
        say(f"stopped by {signal.Signals(signum).name}: the checkpoint did not finish within "
            f"{self.stop_deadline_s:g} s and was abandoned (the previous one is intact); resume with: "
            f"{resume_command(self.dir)}")
        os._exit(128 + signum)

    def _check_stop(self, during: str) -> None:
        if self._stop in STOP_SIGNALS:  # submitit's SIGUSR2 waits for the step boundary: checkpoint, then requeue
            raise _Abandoned(during)

    def _install_signal_handlers(self) -> dict:
        """The stop signals (and SIGUSR2 when submitit handles it) only set a flag: the loop stops at the next step
        boundary, checkpoints and exits; pretraining and an evaluation stop at their next update or env step,
        without a checkpoint (their state is not one to resume from). After a stop signal the process ends
        within :attr:`stop_deadline_s` in any case. Returns the previous handlers."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        sigs = list(STOP_SIGNALS)
        usr2 = getattr(signal, "SIGUSR2", None)
        if usr2 is not None and callable(signal.getsignal(usr2)):  # submitit's checkpoint-and-requeue handler
            sigs.append(usr2)
        return {s: signal.signal(s, self._on_signal) for s in sigs}

    def _start_fresh(self) -> None:
        removed = [name for name in OUTPUTS if (self.dir / name).exists()]
        for name in removed:
            (self.dir / name).unlink()
        if removed:
            print(f"no checkpoint in {self.dir}: starting from scratch (removed {', '.join(removed)} of an earlier "
                  "attempt)", flush=True)

    def run(self) -> dict:
        done = self.finished_summary()
        if done is not None:
            print(f"{self.dir} finished at step {done['step']}: nothing to do (its results are left as they are)",
                  flush=True)
            return done
        cfg, c = self.cfg, self.counters
        resumed = self.checkpoint_path.exists()
        if resumed:
            self.load()
            print(f"resuming {self.dir} from step {c['step']} ({cfg.get('experiment_name')} seed {cfg['seed']}, its "
                  "stored config)", flush=True)
        else:
            self._start_fresh()
        self._open_logs(resumed)
        previous = self._install_signal_handlers()
        try:
            try:
                self._loop()
                if self._stop is None and self.last_eval.get("step") != c["step"]:  # stopped by the time limit
                    self.validate()                                                   # between validation passes
                    self.save()
                report = self.evaluate() if self._stop is None else None
            except _Abandoned as e:
                raise RunInterrupted(self._stop, self.saved_step, self.dir, during=str(e)) from None
            if self._stop is not None:
                self.save()                      # first: nothing written to the console before it can stop it
                self.draw_learning_curve()
                raise RunInterrupted(self._stop, c["step"], self.dir)
        except RunInterrupted:
            if self._deadline is not None:
                self._deadline.cancel()
            self.logger.close()
            handler = previous.get(self._stop)
            if self._stop not in STOP_SIGNALS and callable(handler):
                handler(self._stop, None)        # submitit: requeue this job (it exits here)
            raise
        finally:                                 # the handlers stay until the checkpoint is on disk
            for s, h in previous.items():
                signal.signal(s, h)
        return self._finish(report)

    def _open_logs(self, resumed: bool) -> None:
        """The run's hardware segment (from this step on) and its logger (a resumed run appends)."""
        cfg, c = self.cfg, self.counters
        hw = hardware(self.device)
        c["hardware_segments"].append({"from_step": int(c["step"]), "hardware": kind(hw),
                                       "mkl_avx512_shim": hw["mkl_avx512_shim"]})
        print(f"hardware: {kind(hw)}{', MKL AVX-512 path forced' if hw['mkl_avx512_shim'] else ''}", flush=True)
        self.logger: RunLogger = build(cfg["logger"], "logger", _partial_=True)(run_dir=self.dir, config=cfg,
                                                                      resume_step=c["step"] if resumed else None)

    def _finish(self, report: dict) -> dict:
        """``summary.json`` of the finished run (its reported evaluation ``report``), the last learning curve."""
        c = self.counters
        summary = {"finished": True, "step": c["step"], "updates": c["updates"], "episodes": c["episodes"],
                   "offline": self.offline, "wall_s": round(c["wall_s"], 2),
                   "tables_source": getattr(getattr(base_env(self.eval_env), "world", None), "tables_source", None),
                   **({"precision": self.agent.precision, "precision_reason": self.agent.precision_reason}
                      if hasattr(self.agent, "precision_reason") else {}),
                   "train_cpu_s": round(c["train_cpu_s"], 2), "eval_cpu_s": round(c["eval_cpu_s"], 2),
                   "hardware": hardware(self.device), "hardware_segments": c["hardware_segments"],
                   "best_step": report["best"]["step"],
                   **{f"eval_{k}": v for k, v in report["last"].items()},
                   **{f"best_{k}": v for k, v in report["best"].items() if k != "step"},
                   **{f"validation_{k}": self.last_eval[k] for k in ("success", "goal_rate", "episodes")}}
        write_json(self._summary_path(), summary)
        self.draw_learning_curve()          # with the reported evaluation
        self.logger.close()
        return summary

    def _loop(self) -> None:
        cfg, c = self.cfg, self.counters
        sched = Schedule(cfg, c["step"])
        bar = TrainingProgress(sched.total, c["step"], cfg.get("experiment_name") or "train",
                               "update" if self.offline else "step", sched.every["eval"], disable=not cfg["progress"])
        t_last, cpu_last = time.perf_counter(), time.process_time()
        try:
            while self._stop is None and sched.running(c["step"], c["wall_s"]):  # then run(): final eval, checkpoint
                if self.offline:
                    self.last_train = self._update()
                    c["step"] += 1
                else:
                    self.collect()
                    self.update()
                now, cpu = time.perf_counter(), time.process_time()
                c["wall_s"] += now - t_last
                c["train_cpu_s"] += cpu - cpu_last
                t_last, cpu_last = now, cpu
                bar.update(self.n, c["step"], c["wall_s"], "updates" if self.offline or c["pretrained"] else
                           "random actions")
                if sched.due("log", c["step"]) and self.last_train:
                    self.logger.log("train", c["step"], {**self.last_train, "updates": c["updates"],
                                                         "episodes": c["episodes"], "wall_s": c["wall_s"]})
                if sched.due("eval", c["step"]):
                    stats = self.validate()
                    t_last, cpu_last = time.perf_counter(), time.process_time()  # evaluation is not training
                    loss = self.last_train.get("loss_model", self.last_train.get("loss_total", float("nan")))
                    bar.validated(stats["eval_s"], success=f"{stats['success']:.2f}", puffs=f"{stats['puffs']:.2f}",
                                  loss=f"{loss:.3f}", upd=str(c["updates"]))
                if sched.due("checkpoint", c["step"]):
                    self.save()
        finally:
            bar.close()
