"""Load a training checkpoint and roll the agent out (Hydra app).

    python -m training.evaluate run_dir=outputs/train/tdmpc2/seed0/<time> episodes=100
    python -m training.evaluate run_dir=... mpc=false          # policy prior only
    python -m training.evaluate run_dir=... checkpoint=best    # the best validation checkpoint (best.pt)

Writes ``rollouts.traj.pt`` (the shared trajectory format of :mod:`cellworld.trajectory`, read by
``python -m analysis.analyze``), ``metrics.json`` and, optionally, ``episode.gif`` into
``<run_dir>/evaluate/<time>/``.
"""
from __future__ import annotations

import json
import os
import pathlib
import sys

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from analysis.jsonio import json_safe, write_json
from cellworld.listing import describe_dir

from . import run_dir as _run_dir  # noqa: F401  (registers the launch_id resolver of the output directory)

os.environ.setdefault("RL_WARNINGS", "0")


CHECKPOINTS = {"last": "checkpoint.pt", "best": "best.pt"}


def _checkpoint_of(run_dir, which: str = "last") -> pathlib.Path:
    if which not in CHECKPOINTS:
        raise ValueError(f"checkpoint must be one of {sorted(CHECKPOINTS)}, got {which!r}")
    path = pathlib.Path(run_dir) / CHECKPOINTS[which]
    if not path.is_file():
        raise FileNotFoundError(f"no {CHECKPOINTS[which]} in {str(run_dir)!r}: pass the directory of a training run")
    return path


def _recompose(run_dir) -> dict:
    """The config of a run's stored overrides (checked: :func:`training.run_dir.check_overrides`), composed from
    today's ``conf/``; inside an app (evaluate, policy_kl: Hydra already initialised on ``conf/``) with its
    Hydra, else with a Hydra of its own."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from .run_dir import stored_overrides

    overrides = stored_overrides(run_dir)

    def train_cfg():
        return OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True,
                                      enum_to_str=True)
    if GlobalHydra.instance().is_initialized():
        return train_cfg()
    conf = pathlib.Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return train_cfg()


_OLD = ("it was saved by an older micebench, before the configs named their classes (_target_): evaluate it with "
        "the micebench version that trained it, or retrain it")


def _with_targets(cfg: dict, run_dir, path) -> dict:
    """``cfg`` with the ``_target_`` keys of its run's stored overrides where an old run lacks them
    (:func:`training.run_dir.with_targets`); an old run that cannot be completed is refused naming it."""
    from .checkpoint import CheckpointError
    from .run_dir import RunDirError, with_targets
    from .setup import OLD_LAYOUT

    if "_target_" in (cfg.get("agent") or {}):
        return cfg
    old = [".".join(k) for k in OLD_LAYOUT if isinstance(cfg.get(k[0]), dict) and k[1] in cfg[k[0]]]
    if old:
        raise CheckpointError(f"{path}: its stored config has keys of an earlier layout ({', '.join(old)}): {_OLD}")
    try:
        return with_targets(cfg, lambda: _recompose(run_dir))
    except RunDirError as e:
        raise CheckpointError(f"{path}: {_OLD}; its stored overrides cannot be recomposed: {e}") from None
    except Exception as e:  # noqa: BLE001: Hydra's composition errors (an override today's conf/ lacks)
        text = (str(e).strip().splitlines() or [""])[0][:200]
        raise CheckpointError(f"{path}: {_OLD}; its stored overrides no longer compose ({type(e).__name__}: "
                              f"{text})") from None


def load_agent(run_dir, device="cpu", checkpoint: str = "last"):
    """(training config, agent with the weights of its ``last`` or ``best`` checkpoint) of a training run directory."""
    from .checkpoint import CheckpointError, check_fits, load_checkpoint, mismatch
    from .setup import check_run, make_agent, make_env, make_intrinsic
    from .targets import check_targets, walk

    path = _checkpoint_of(run_dir, checkpoint)
    state = load_checkpoint(path, map_location=device)
    cfg = state.get("config")
    if not isinstance(cfg, dict) or not {"env", "intrinsic", "agent"} <= cfg.keys() or "agent" not in state:
        raise CheckpointError(f"{path}: not a training checkpoint (needs 'agent' and a 'config' with env, intrinsic "
                              "and agent)")
    try:
        for _ in walk(cfg, where=f"{path} (its stored config)"):  # bounded before any other walk
            pass
    except ValueError as e:
        raise CheckpointError(str(e)) from None
    cfg = _with_targets(cfg, run_dir, path)
    check_targets(cfg, source=f"{path} (its stored config)")   # it names no code but the project's own classes
    try:
        check_run(cfg)
        intrinsic = make_intrinsic(cfg)
        env = make_env(cfg["env"], 1, device, intrinsic)
        agent = make_agent(cfg, env, device, intrinsic)
    except ValueError as e:   # a size out of its range, a component's own check
        raise CheckpointError(f"{path} (its stored config): {e}") from None
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: its stored config cannot build the agent ({type(e).__name__}: {e}); "
                              "evaluate it with the micebench version that trained it, or retrain it") from None
    check_fits(path, {"agent": agent.state_dict()}, state)
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError, ValueError, TypeError, IndexError) as e:
        raise mismatch(path, e) from None
    return cfg, agent


def run(cfg: DictConfig, out_dir) -> dict:
    from cellworld.render import write_video
    from cellworld.trajectory import record_episodes

    from .setup import base_env, make_env, make_intrinsic
    from .trainer import episode_stats

    torch.set_num_threads(int(cfg.num_threads))
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_cfg, agent = load_agent(cfg.run_dir, cfg.device, str(cfg.checkpoint))
    env = make_env(train_cfg["env"], int(cfg.num_envs), cfg.device, make_intrinsic(train_cfg),
                   episode_mode=cfg.episode_mode)
    plans = hasattr(agent, "planner")              # TD-MPC2 plans; the model-free agents act directly
    how = ("MPC" if cfg.mpc else "policy prior") if plans else "deterministic"
    with agent.eval_policy(mpc=bool(cfg.mpc), seed=int(cfg.seed)) as policy:
        traj = record_episodes(env, policy, int(cfg.episodes), seed=int(cfg.seed),
                               condition=train_cfg.get("experiment_name"), source="agent", progress=bool(cfg.progress),
                               notes=f"{how} rollouts of the {cfg.checkpoint} checkpoint of {cfg.run_dir}")
    traj.meta.update(seed=int(train_cfg["seed"]))
    traj.save(out / "rollouts.traj.pt")
    metrics = {**episode_stats(traj), "episodes": int(cfg.episodes), "policy": how, "checkpoint": str(cfg.checkpoint)}
    write_json(out / "metrics.json", metrics)
    if cfg.gif:
        frames = _replay_frames(base_env(env).world, traj, 0)
        write_video(frames, out / "episode.gif", fps=8)
    return metrics


def _replay_frames(world, traj, index: int):
    """Frames of episode ``index`` drawn from its recorded poses."""
    from cellworld.render import render_frame

    length = int(traj.length[index])
    prey, pred = traj["prey_pose"][index], traj["predator_pose"][index]
    vis = traj["predator_visible"][index]
    frames = []
    for t in range(length + 1):
        frames.append(render_frame(world, prey[t, :2], torch.rad2deg(prey[t, 2]), pred[t, :2],
                                   torch.rad2deg(pred[t, 2]), predator_visible=bool(vis[t]),
                                   trail=prey[: t + 1, :2]))
    return frames


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    from .checkpoint import CheckpointError
    from .targets import TargetError

    try:
        metrics = run(cfg, HydraConfig.get().runtime.output_dir)
    except (CheckpointError, TargetError) as e:  # a run directory that cannot be evaluated: one line, exit 2
        print(f"error: {e}", file=sys.stderr, flush=True)
        sys.exit(2)
    print(json.dumps(json_safe(metrics), indent=2))
    print(describe_dir(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    from analysis.stored import check_arguments

    check_arguments(sys.argv[1:])   # before Hydra parses them
    # check run_dir before Hydra creates <run_dir>/evaluate/<time> (a typo must not leave a directory behind)
    given = [a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("run_dir=")]
    if not given and not {"--help", "-h", "--cfg", "-c", "--info", "--hydra-help"} & set(sys.argv[1:]):
        sys.exit("error: pass run_dir=<a training run directory> (the folder holding checkpoint.pt)")
    which = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("checkpoint=")), "last")
    for run_dir in given:
        try:
            _checkpoint_of(run_dir, which)
        except (FileNotFoundError, ValueError) as err:
            sys.exit(f"error: {err}")
    main()
