"""Train an agent in the cellworld arena (Hydra app).

    python -m training.train                                  # TD-MPC2, small model, 100k steps
    python -m training.train experiment=vp_tdmpc2 seed=1
    python -m training.train debug=tiny                       # seconds
    python -m training.train agent=sac                        # SAC; agent=dqn: double DQN on the 295 cells
    python -m training.train agent=iql                        # offline IQL on the shipped mouse episodes
    python -m training.train agent=iql data.paths=[<mouse JSON files or folders>, <run>/rollouts.traj.pt]
    python -m training.train -m experiment=tdmpc2,per,tisb,smirl,vp_tdmpc2 seed=0,1,2   # ablation sweep
    python -m training.train -m hydra/launcher=local ...      # the same with parallel joblib workers

Each run writes to its own directory (printed at start): the resolved config and overrides (``.hydra/``, written
once), train.csv, eval.csv, checkpoint.pt, rollouts.traj.pt (last evaluation) and summary.json. A multirun job's
directory is named by its overrides (``<sweep dir>/<override_dirname>``), so every job is its own run and
re-launching a sweep resumes unfinished jobs and skips finished ones. ``hydra.run.dir=<dir>`` alone resumes a run
with its stored config; other overrides that change it are refused (:mod:`training.run_dir`). SIGINT / SIGTERM /
SIGHUP checkpoint and exit (code 128 + signal) whatever stdout and stderr are connected to (a closed pipe, a closed
terminal: :mod:`training.console`); under submitit, its preemption signal checkpoints and requeues. The last line
names the run's stored experiment and seed and what its directory holds.
"""
from __future__ import annotations

import hashlib
import os
import pathlib
import re
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from . import run_dir as _run_dir  # noqa: F401  (registers the launch_id resolver of the run directory)

os.environ.setdefault("RL_WARNINGS", "0")  # torchrl's C++ extension does not load on torch 2.13


def run_id(override_dirname: str) -> str:
    """A multirun job's directory name: its overrides (``hydra.job.override_dirname``), made path-safe; a hash is
    appended when characters had to be replaced or the name was cut, so two jobs never share a directory."""
    if not override_dirname:
        return "defaults"
    safe = re.sub(r"[^A-Za-z0-9=,._+\-]", "-", override_dirname)
    if safe == override_dirname and len(safe) <= 120:
        return safe
    return f"{safe[:100]}-{hashlib.sha1(override_dirname.encode()).hexdigest()[:8]}"


def gpus_for(device) -> int:
    """GPUs a SLURM job asks for (conf/hydra/launcher/slurm.yaml): one for ``device=cuda`` / ``cuda:<i>``, none
    otherwise (``auto`` picks a GPU only where the job was given one: ask with ``device=cuda``)."""
    return 1 if str(device).startswith("cuda") else 0


if not OmegaConf.has_resolver("run_id"):
    OmegaConf.register_new_resolver("run_id", run_id)
if not OmegaConf.has_resolver("gpus_for"):
    OmegaConf.register_new_resolver("gpus_for", gpus_for)


def _compose(overrides: list[str]) -> dict:
    from hydra import compose

    from .configs import apply_swaps

    cfg = compose(config_name="train", overrides=overrides)
    apply_swaps(cfg, say=lambda message: None)
    return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)


class StoppedEarly(BaseException):
    """A stop signal before the trainer took the signals over (start-up: imports, building the run)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)


def _stop_early(signum, frame):
    raise StoppedEarly(signum)


class LaunchError(ValueError):
    """A launch refused before anything is written: a config that fails validation."""


def run(cfg: DictConfig, run_dir: str, overrides: list[str] = (), member_dirs: list | None = None) -> dict:
    """Open (or resume) the run in ``run_dir`` and train it; see the module docstring. A new run's config is
    validated before its directory is written to (:class:`LaunchError`). ``members`` > 1: the members' runs
    (:mod:`training.members`, in ``member_dirs``; the first is ``run_dir``), trained together; returns the first's
    summary."""
    from .run_dir import RunLock, open_run, stored_config
    from .targets import check_new_keys, check_targets
    from .trainer import Trainer

    resolved = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    if int(resolved.get("members") or 1) > 1:
        from .members import MembersLaunchError, run_members

        try:
            check_new_keys(overrides, cfg)
        except ValueError as e:
            raise LaunchError(str(e)) from None
        try:
            return run_members(resolved, run_dir, list(overrides), member_dirs, _compose)[0]
        except MembersLaunchError as e:
            raise LaunchError(str(e)) from None
    trainer = None
    if stored_config(run_dir) is None:   # a new run: a bad config is refused before anything of it is written
        existed = pathlib.Path(run_dir).exists()
        try:
            check_new_keys(overrides, cfg)
            check_targets(resolved, source="this launch's config")
            trainer = Trainer(resolved, run_dir)  # builds env, agent and buffer: the parts check each other here
        except ValueError as e:
            if not existed and pathlib.Path(run_dir).is_dir() and not any(pathlib.Path(run_dir).iterdir()):
                pathlib.Path(run_dir).rmdir()     # the empty folder the trainer made
            raise LaunchError(str(e)) from None
    print(f"run directory: {run_dir}", flush=True)
    with RunLock(run_dir):
        run_cfg = open_run(run_dir, resolved, list(overrides), _compose)
        if trainer is None or run_cfg != resolved:   # resumed, or another launch wrote the run meanwhile
            trainer = Trainer(run_cfg, run_dir)
        return trainer.run()


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> float:
    import json
    import signal

    from .configs import apply_swaps
    from .console import say
    from .run_dir import RunDirError, discard_fresh_dir, stored_config
    from .trainer import RunInterrupted, resume_command

    apply_swaps(cfg)   # buffer.sampler._target_=<class> on the command line: the node typed by that class
    hc = HydraConfig.get()
    run_dir = hc.runtime.output_dir
    dirs = _member_dirs(cfg, hc)
    try:
        summary = run(cfg, run_dir, list(hc.overrides.task), dirs)
    except (KeyboardInterrupt, StoppedEarly) as e:
        signum = getattr(e, "signum", signal.SIGINT)
        then = (f"resume with: {resume_command(run_dir)}" if stored_config(run_dir) is not None
                else "nothing of the run was written: start it again with the same command")
        say(f"stopped by {signal.Signals(signum).name} outside the training loop (building or opening the run); {then}")
        sys.exit(128 + signum)
    except LaunchError as e:
        discard_fresh_dir(hc.runtime.output_dir)  # only Hydra's log in it: nothing of a run is left behind
        print(f"error: {e}", file=sys.stderr, flush=True)
        sys.exit(2)
    except RunDirError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        sys.exit(2)
    except RunInterrupted as e:      # the checkpoint is on disk: the message may find no reader (say)
        say(str(e))
        sys.exit(128 + e.signum)
    for d in dirs[1:]:                # the other members (training.members): their own lines
        _say_done(d, json.loads((pathlib.Path(d) / "summary.json").read_text()), cfg)
    _say_done(run_dir, summary, cfg)
    return float(summary.get("eval_success", 0.0))


def _say_done(run_dir, summary: dict, cfg) -> None:
    """The last lines of a run: its stored experiment and seed, what it did, what its directory holds."""
    from cellworld.listing import describe_dir

    from .run_dir import stored_config

    stored = stored_config(run_dir) or OmegaConf.to_container(cfg)   # a resumed run trains its stored config
    steps = "" if summary["offline"] else f"{summary['step']} env steps, "
    print(f"{stored['experiment_name']} seed {stored['seed']}: {steps}{summary['updates']} updates, "
          f"eval success {summary.get('eval_success', float('nan')):.2f}, puffs {summary.get('eval_puffs', 0):.2f} "
          f"({summary['wall_s']:.0f} s)")
    print(describe_dir(run_dir))


def _member_dirs(cfg: DictConfig, hc) -> list:
    """The run directories of ``members=M`` (:func:`training.members.member_dirs`; a multirun's are named by
    their overrides, like separate jobs); ``[output_dir]`` for a single run."""
    from hydra.types import RunMode

    from .members import member_dirs, member_seeds

    if int(cfg.get("members") or 1) <= 1:
        return [hc.runtime.output_dir]
    multirun = hc.mode == RunMode.MULTIRUN
    return member_dirs(hc.runtime.output_dir, member_seeds(cfg), list(hc.overrides.task),
                       sweep_dir=hc.sweep.dir if multirun else None,
                       exclude=hc.job.config.override_dirname.exclude_keys if multirun else (), job_name=run_id)


def check_launcher(argv: list[str]) -> None:
    """Refuse ``hydra/launcher=slurm`` in one line where it cannot submit (no ``sbatch`` on PATH), before Hydra
    writes a sweep directory."""
    import shutil

    if "hydra/launcher=slurm" in argv and shutil.which("sbatch") is None:
        sys.exit("error: hydra/launcher=slurm submits jobs with sbatch, which this machine does not have: launch from "
                 "the cluster's login node, or use hydra/launcher=local here")


if __name__ == "__main__":
    import signal

    from modules.mkl_path import ensure

    ensure()                       # AMD CPUs with AVX-512: re-executes once with MKL's AVX-512 kernels (modules/mkl_path.py)
    from .configs import load_plugins
    from .console import STOP_SIGNALS, say, tolerate_closed_output

    tolerate_closed_output()       # before Hydra's logging and the progress bar take references to the streams
    for sig in STOP_SIGNALS:       # SIGINT raises KeyboardInterrupt already; the trainer takes them over later
        if sig != signal.SIGINT:
            signal.signal(sig, _stop_early)
    try:
        check_launcher(sys.argv[1:])
        load_plugins()      # plugins=[mypkg]: imported (their schemas registered) before Hydra composes
        main()
    except (KeyboardInterrupt, StoppedEarly) as e:   # before main() opened the run: nothing of it was written
        signum = getattr(e, "signum", signal.SIGINT)
        say(f"stopped by {signal.Signals(signum).name} while starting: nothing of the run was written; start it "
            "again with the same command")
        sys.exit(128 + signum)
