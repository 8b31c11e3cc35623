"""``members=M``: M seeds of one configuration trained in one process, their updates stacked.

    python -m training.train debug=tiny seed=0 members=2          # seeds 0 and 1, one process
    python -m training.train -m experiment=tdmpc2 seed=0,2 members=2  # seeds 0-3 in two processes

Each member is a whole :class:`training.trainer.Trainer` of its seed (``seed``, ``seed + 1``, ...,
``seed + M - 1``): its own env batch, replay buffer, generators, state of torch's global generator, validation,
reported evaluation, checkpoints, logs and run directory, which is the directory a separate run of that seed
would have (:func:`member_dirs`: in a multirun the one named by its overrides, ``members`` being a runtime key
like ``num_threads``). The study command, the report and a resume see M ordinary runs; a member's directory
also resumes alone (``hydra.run.dir=<dir>``, as a single run).

The members run in lockstep (one config: the same schedule of env steps, updates, validation passes and
checkpoints). Collection, planning, validation and evaluation run member by member (the MPPI planner is not
stacked: on a CPU its cost is per member anyway); every update is one stacked update of all M members
(:class:`training.agents.stacked_tdmpc2.StackedTDMPC2`, ``torch.func.vmap`` over the stacked weights), which
equals the M separate updates to float rounding. So a member's run equals the separate run of its seed to
rounding, not bit for bit (tests/test_members.py). The wall-clock of the process is each member's ``wall_s``;
its training CPU time is shared equally (``train_cpu_s`` is 1/M of the process's).

When it pays: on a GPU, where a small model's update is bound by kernel launches that the stack pays once for
M members. On a CPU the arithmetic dominates: the measured gain was only 1.21-1.36x.
"""
from __future__ import annotations

import contextlib
import math
import pathlib
import signal
import threading
import time

import torch

from .console import STOP_SIGNALS
from .progress import TrainingProgress
from .schedule import Schedule
from .trainer import RunInterrupted, Trainer, _Abandoned


class MemberRNG:
    """A member's own state of torch's global generator (the one third-party code and dropout draw from), put in
    place while the member runs: ``with rng: ...``. Created right after the member's Trainer seeded it."""

    def __init__(self):
        self.state = torch.get_rng_state()
        self._outer: list[torch.Tensor] = []

    def __enter__(self) -> "MemberRNG":
        self._outer.append(torch.get_rng_state())
        torch.set_rng_state(self.state)
        return self

    def __exit__(self, *exc) -> None:
        self.state = torch.get_rng_state()
        torch.set_rng_state(self._outer.pop())


def member_seeds(cfg: dict) -> list[int]:
    """The members' seeds: ``seed`` .. ``seed + members - 1``."""
    return [int(cfg["seed"]) + m for m in range(int(cfg.get("members") or 1))]


def member_overrides(overrides: list[str], seed: int, first: int) -> list[str]:
    """A member's command-line overrides: the launch's (the first member, seed ``first``), else the launch's with
    ``seed=<seed>`` (replacing its seed, or added)."""
    from .run_dir import override_key

    if seed == first:
        return list(overrides)
    return [o for o in overrides if override_key(o) != "seed"] + [f"seed={seed}"]


def member_dirs(run_dir, seeds: list[int], overrides: list[str], sweep_dir=None, exclude=(),
                job_name=None) -> list[pathlib.Path]:
    """Where each member's run lives: the launch's ``run_dir`` for the first; for the others, in a multirun
    (``sweep_dir`` given), the job directory of a separate run of that seed (named by its overrides as Hydra names
    it: sorted, ``exclude`` keys left out, then ``job_name``, :func:`training.train.run_id`, makes it path-safe);
    else ``run_dir`` with its path component ``seed<first>`` replaced by ``seed<s>`` (the default
    ``hydra.run.dir``), or, without one, ``<run_dir>-seed<s>``."""
    from .run_dir import override_key

    run_dir = pathlib.Path(run_dir)
    out = [run_dir]
    for s in seeds[1:]:
        if sweep_dir is not None:
            lines = sorted(o for o in member_overrides(overrides, s, seeds[0]) if override_key(o) not in set(exclude))
            out.append(pathlib.Path(sweep_dir) / job_name(",".join(lines)))
        elif f"seed{seeds[0]}" in run_dir.parts:
            parts = [f"seed{s}" if p == f"seed{seeds[0]}" else p for p in run_dir.parts]
            out.append(pathlib.Path(*parts))
        else:
            out.append(run_dir.with_name(f"{run_dir.name}-seed{s}"))
    return out


class MembersLaunchError(ValueError):
    """A member's new run refused before anything of it is written (its config fails validation)."""


class MembersInterrupted(RunInterrupted):
    """A stop signal: every member checkpointed (or, during pretraining or an evaluation, kept its last one)."""

    def __init__(self, signum: int, step: int, dirs, during: str | None = None):
        super().__init__(signum, step, dirs[0], during)
        name = signal.Signals(signum).name
        what = (f"at step {step}: every member's checkpoint saved" if during is None else
                f"during {during}: no new checkpoints (each member keeps its last one)")
        listed = ", ".join(str(d) for d in dirs)
        self.args = (f"stopped by {name} {what} ({listed}); resume with the same command (or each directory "
                     "alone: python -m training.train hydra.run.dir=<dir>)",)

    def __str__(self) -> str:
        return self.args[0]


class Members:
    """M :class:`Trainer` s of one config in lockstep, their updates one stacked update (see the module docstring).

    Args:
        trainers: the members, built for their seeds and run directories (none finished).
        rngs: each member's :class:`MemberRNG`.
    """

    def __init__(self, trainers: list[Trainer], rngs: list[MemberRNG]):
        from .agents.stacked_tdmpc2 import StackedTDMPC2

        if any(t.offline for t in trainers):
            raise ValueError("members=M trains online agents (TD-MPC2): offline agents train as separate runs")
        self.trainers, self.rngs = trainers, rngs
        self.stack = StackedTDMPC2([t.agent for t in trainers])
        self._stop: int | None = None
        self._deadline: threading.Timer | None = None

    @property
    def dirs(self) -> list[pathlib.Path]:
        return [t.dir for t in self.trainers]

    def each(self):
        """(trainer, its RNG in place) for every member, one after the other."""
        for t, rng in zip(self.trainers, self.rngs):
            with rng:
                yield t

    # ------------------------------------------------------------------ signals
    def _on_signal(self, signum, frame) -> None:
        if self._stop is None and signum in STOP_SIGNALS:
            self._deadline = threading.Timer(self.trainers[0].stop_deadline_s, self.trainers[0]._abandon, (signum,))
            self._deadline.daemon = True
            self._deadline.start()
        self._stop = signum
        for t in self.trainers:   # their evaluations and pretraining check it
            t._stop = signum

    def _install_signal_handlers(self) -> dict:
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, self._on_signal) for s in STOP_SIGNALS}

    # ------------------------------------------------------------------ updates
    def _update(self) -> None:
        """One stacked update: each member samples its own batch, then all step together."""
        batches, infos = [], []
        for t in self.each():
            h = t.agent.slice_len
            batch, info = t.rb.sample(return_info=True)
            batches.append(batch.reshape(-1, h) if h > 1 else batch)
            infos.append(info)
        results = self.stack.update(batches, self.rngs)
        for t, batch, info, (metrics, _) in zip(self.each(), batches, infos, results):
            t.rb.update_tensordict_priority(batch)
            if "negative_share" in info:
                metrics["negative_share"] = float(info["negative_share"])
            t.counters["updates"] += 1
            t.last_train = metrics

    def update(self) -> None:
        """The updates of this env step (Trainer.update's schedule, the same for every member)."""
        ts = self.trainers
        ready = [t.counters["step"] >= t.seed_steps and len(t.rb) >= t.agent.slice_len * 2 for t in ts]
        if not any(ready):
            return
        if not all(ready):
            raise RuntimeError(f"the members' replay buffers hold {[len(t.rb) for t in ts]} transitions at step "
                               f"{ts[0].counters['step']}: too few for a window in some, so their updates would not "
                               "run in lockstep; raise seed_steps, or train these seeds as separate runs")
        if not ts[0].counters["pretrained"]:
            for _ in range(ts[0].pretrain_updates):
                ts[0]._check_stop("pretraining")
                self._update()
            for t in ts:
                t.counters["pretrained"] = True
            return
        n_updates = 0
        for t in ts:
            c = t.counters
            c["update_credit"] += float(t.cfg["utd_ratio"]) * t.n
            n_updates = math.floor(c["update_credit"])
            c["update_credit"] -= n_updates
        for _ in range(n_updates):
            self._update()

    # ------------------------------------------------------------------ main
    def run(self) -> list[dict]:
        """Train every member to its end (or a stop signal); their summaries."""
        for t in self.each():
            resumed = t.checkpoint_path.exists()
            if resumed:
                t.load()
                print(f"resuming {t.dir} from step {t.counters['step']} ({t.cfg.get('experiment_name')} seed "
                      f"{t.cfg['seed']}, its stored config)", flush=True)
            else:
                t._start_fresh()
            t._open_logs(resumed)
        steps = [t.counters["step"] for t in self.trainers]
        if len(set(steps)) > 1:
            raise ValueError(f"the members' checkpoints are at different steps ({dict(zip(map(str, self.dirs), steps))}):"
                             " they cannot train in lockstep; resume each directory alone "
                             "(python -m training.train hydra.run.dir=<dir>)")
        self.stack.restack()
        first = self.trainers[0]
        previous = self._install_signal_handlers()
        try:
            try:
                self._loop()
                if self._stop is None and first.last_eval.get("step") != first.counters["step"]:  # the time limit
                    self.stack.sync_members()
                    for t in self.each():
                        t.validate()
                        t.save()
                reports = [t.evaluate() for t in self.each()] if self._stop is None else None
            except _Abandoned as e:
                raise MembersInterrupted(self._stop, first.saved_step, self.dirs, during=str(e)) from None
            if self._stop is not None:
                self.stack.sync_members()
                for t in self.each():
                    t.save()
                for t in self.each():
                    t.draw_learning_curve()
                raise MembersInterrupted(self._stop, first.counters["step"], self.dirs)
        except RunInterrupted:
            if self._deadline is not None:
                self._deadline.cancel()
            for t in self.trainers:
                t.logger.close()
            raise
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        return [t._finish(report) for t, report in zip(self.each(), reports)]

    def _loop(self) -> None:
        first = self.trainers[0]
        cfg, c = first.cfg, first.counters
        sched, m = Schedule(cfg, c["step"]), len(self.trainers)
        bar = TrainingProgress(sched.total, c["step"], f"{cfg.get('experiment_name') or 'train'} x{m} members",
                               "step", sched.every["eval"], disable=not cfg["progress"])
        t_last, cpu_last = time.perf_counter(), time.process_time()
        try:
            while self._stop is None and sched.running(c["step"], c["wall_s"]):
                for t in self.each():
                    t.collect()
                self.update()
                now, cpu = time.perf_counter(), time.process_time()
                for t in self.trainers:            # the process's wall-clock is each member's; its CPU is shared
                    t.counters["wall_s"] += now - t_last
                    t.counters["train_cpu_s"] += (cpu - cpu_last) / m
                t_last, cpu_last = now, cpu
                bar.update(first.n, c["step"], c["wall_s"], "updates" if c["pretrained"] else "random actions")
                if sched.due("log", c["step"]):
                    for t in self.trainers:
                        if t.last_train:
                            tc = t.counters
                            t.logger.log("train", tc["step"], {**t.last_train, "updates": tc["updates"],
                                                               "episodes": tc["episodes"], "wall_s": tc["wall_s"]})
                evaluate, checkpoint = sched.due("eval", c["step"]), sched.due("checkpoint", c["step"])
                if evaluate or checkpoint:
                    self.stack.sync_members()      # best.pt and checkpoint.pt hold each member's own Adam state
                if evaluate:
                    stats = [t.validate() for t in self.each()]
                    t_last, cpu_last = time.perf_counter(), time.process_time()
                    loss = first.last_train.get("loss_model", float("nan"))
                    bar.validated(sum(s["eval_s"] for s in stats), success=f"{stats[0]['success']:.2f}",
                                  puffs=f"{stats[0]['puffs']:.2f}", loss=f"{loss:.3f}", upd=str(c["updates"]))
                if checkpoint:
                    for t in self.each():
                        t.save()
        finally:
            bar.close()


def run_members(cfg: dict, run_dir, overrides: list[str], dirs: list[pathlib.Path] | None,
                compose) -> list[dict]:
    """Open (or resume) every member's run and train them together (``python -m training.train members=M``);
    members whose run already finished are left as they are (one left: it trains as a single run). ``cfg``: the
    launch's resolved config; ``dirs``: the members' run directories (:func:`member_dirs`; default: ``run_dir``
    and its siblings); ``compose``: overrides → resolved config (for :func:`training.run_dir.open_run`). A new
    member's config is validated before its directory is written to (:class:`MembersLaunchError`). Returns the
    summaries, in seed order."""
    from .run_dir import discard_fresh_dir

    seeds = member_seeds(cfg)
    dirs = [pathlib.Path(d) for d in (dirs or member_dirs(run_dir, seeds, overrides))]
    if len(set(dirs)) != len(dirs):
        raise MembersLaunchError(f"the members' run directories are not distinct: {[str(d) for d in dirs]}")
    try:
        return _train_members(cfg, seeds, dirs, overrides, compose)
    except MembersLaunchError:
        for d in dirs[1:]:              # the folders this launch made for the others (the first: train.main's)
            discard_fresh_dir(d)
        raise


def _train_members(cfg, seeds, dirs, overrides, compose) -> list[dict]:
    from .run_dir import RunLock, open_run, stored_config
    from .targets import check_targets

    with contextlib.ExitStack() as locks:
        for d in dirs:
            locks.enter_context(RunLock(d))
        summaries: dict[int, dict] = {}
        trainers, rngs = [], []
        for s, d in zip(seeds, dirs):
            c, ovr = {**cfg, "seed": s}, member_overrides(overrides, s, seeds[0])
            trainer = None
            if stored_config(d) is None:   # a new run: a bad config is refused before anything of it is written
                try:
                    check_targets(c, source="this launch's config")
                    trainer = Trainer(c, d)
                except ValueError as e:
                    raise MembersLaunchError(str(e)) from None
            print(f"run directory: {d}", flush=True)
            run_cfg = open_run(d, c, ovr, compose)
            if trainer is None or run_cfg != c:
                trainer = Trainer(run_cfg, d)
            rng = MemberRNG()            # torch's global generator as this member's Trainer left it
            done = trainer.finished_summary()
            if done is not None:
                print(f"{d} finished at step {done['step']}: nothing to do (its results are left as they are)",
                      flush=True)
                summaries[s] = done
            else:
                trainers.append(trainer)
                rngs.append(rng)
        if len(trainers) == 1:
            with rngs[0]:
                summaries[int(trainers[0].cfg["seed"])] = trainers[0].run()
        elif trainers:
            for t, summary in zip(trainers, Members(trainers, rngs).run()):
                summaries[int(t.cfg["seed"])] = summary
    return [summaries[s] for s in seeds]
