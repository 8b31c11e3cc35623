"""Load a training checkpoint and roll the agent out (Hydra app).

    python -m training.evaluate run_dir=outputs/train/tdmpc2/seed0/<time> episodes=100
    python -m training.evaluate run_dir=... mpc=false          # policy prior only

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

os.environ.setdefault("RL_WARNINGS", "0")


def _checkpoint_of(run_dir) -> pathlib.Path:
    path = pathlib.Path(run_dir) / "checkpoint.pt"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint.pt in {str(run_dir)!r}: pass the directory of a training run")
    return path


def _recompose(run_dir) -> dict:
    """The config of a run's stored overrides, composed from today's ``conf/``."""
    import yaml
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from .run_dir import OVERRIDES

    path = pathlib.Path(run_dir) / OVERRIDES
    overrides = (yaml.safe_load(path.read_text()) or []) if path.exists() else []
    conf = pathlib.Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True, enum_to_str=True)


def load_agent(run_dir, device="cpu"):
    """(training config, agent with the checkpoint's weights) of a training run directory."""
    from .checkpoint import CheckpointError, load_checkpoint
    from .run_dir import with_targets
    from .setup import make_agent, make_env

    path = _checkpoint_of(run_dir)
    state = load_checkpoint(path, map_location=device)
    cfg = state.get("config")
    if not isinstance(cfg, dict) or not {"env", "intrinsic", "agent"} <= cfg.keys() or "agent" not in state:
        raise CheckpointError(f"{path}: not a training checkpoint (needs 'agent' and a 'config' with env, intrinsic "
                              "and agent)")
    cfg = with_targets(cfg, lambda: _recompose(run_dir))
    env = make_env(cfg["env"], 1, device, cfg["intrinsic"])
    agent = make_agent(cfg, env, device)
    agent.load_state_dict(state["agent"])
    return cfg, agent


def run(cfg: DictConfig, out_dir) -> dict:
    from cellworld.render import write_video
    from cellworld.trajectory import record_episodes

    from .setup import base_env, make_env
    from .trainer import episode_stats

    torch.set_num_threads(int(cfg.num_threads))
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    train_cfg, agent = load_agent(cfg.run_dir, cfg.device)
    env = make_env(train_cfg["env"], int(cfg.num_envs), cfg.device, train_cfg["intrinsic"],
                   episode_mode=cfg.episode_mode)
    plans = hasattr(agent, "planner")              # TD-MPC2 plans; the model-free agents act directly
    how = ("MPC" if cfg.mpc else "policy prior") if plans else "deterministic"
    with agent.eval_policy(mpc=bool(cfg.mpc)) as policy:
        traj = record_episodes(env, policy, int(cfg.episodes), seed=int(cfg.seed),
                               condition=train_cfg.get("experiment_name"), source="agent", progress=bool(cfg.progress),
                               notes=f"{how} rollouts of {cfg.run_dir}")
    traj.meta.update(seed=int(train_cfg["seed"]))
    traj.save(out / "rollouts.traj.pt")
    metrics = {**episode_stats(traj), "episodes": int(cfg.episodes), "policy": how}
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
    metrics = run(cfg, HydraConfig.get().runtime.output_dir)
    print(json.dumps(json_safe(metrics), indent=2))


if __name__ == "__main__":
    # check run_dir before Hydra creates <run_dir>/evaluate/<time> (a typo must not leave a directory behind)
    for arg in sys.argv[1:]:
        if arg.startswith("run_dir="):
            try:
                _checkpoint_of(arg.split("=", 1)[1])
            except FileNotFoundError as err:
                sys.exit(f"error: {err}")
    main()
