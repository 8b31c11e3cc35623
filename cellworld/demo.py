"""Demo job: roll out a scripted or random policy in N batched BotEvade arenas and write, to the Hydra run
directory, ``summary.json`` (success rate, puffs per episode, episode length, predator-visible share), a GIF of
one episode and a PNG of the arena.

    python -m cellworld.demo                         # random policy, 32 episodes on 16 arenas
    python -m cellworld.demo policy=cautious env=paper_text episodes=100
"""
from __future__ import annotations

import dataclasses
import inspect
import json
import pathlib
import time
import typing

import hydra
import torch
from hydra.core.config_store import ConfigStore
from hydra.utils import get_object, instantiate
from omegaconf import MISSING, DictConfig, OmegaConf
from tqdm import tqdm

from .config import BotEvadeEnvConfig
from .listing import describe_dir
from .render import write_video

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"
#: the parameters of a policy builder that the demo binds: not options of its node
POLICY_BOUND = ("num_envs", "generator")


def policy_schema(target: str) -> type:
    """The schema of a ``conf/policy`` node naming the builder ``target`` (:mod:`cellworld.policies`): its keyword
    options less :data:`POLICY_BOUND`, typed by their annotations, with the signature's defaults (a default is
    written once, in the builder; this package sits below the training app's scan, ``training.configs``)."""
    fn = get_object(target)
    hints = typing.get_type_hints(fn)
    options = [p for name, p in inspect.signature(fn).parameters.items() if name not in POLICY_BOUND]
    schema = dataclasses.make_dataclass(f"{fn.__name__}_schema", [("_target_", str, target)] + [
        (p.name, hints.get(p.name, typing.Any), MISSING if p.default is p.empty else p.default) for p in options])
    schema.__module__ = __name__
    return schema


def policy_node(name: str) -> DictConfig:
    """The node of ``conf/policy/<name>.yaml`` typed by its builder's schema (:func:`policy_schema`): the options
    the file sets over the signature's defaults.

    Raises:
        ValueError: no such file, naming the policies there."""
    path = CONF / "policy" / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown policy {name!r}: choose from {policy_names()}")
    node = OmegaConf.load(path)
    return OmegaConf.merge(OmegaConf.structured(policy_schema(node._target_)), node)


def policy_names() -> list[str]:
    """The demo's policies: the files of ``conf/policy``."""
    return sorted(f.stem for f in (CONF / "policy").glob("*.yaml"))


def register_configs() -> None:
    """Store the schemas ``conf/demo.yaml`` merges under its choices in Hydra's ConfigStore: ``schema/env/<option>``
    (every env option builds :class:`cellworld.BotEvadeEnv`; the training app derives the env's from the same
    class: training/configs.py) and ``schema/policy/<option>``, the signature of the builder each file names."""
    cs = ConfigStore.instance()
    for f in sorted((CONF / "env").glob("*.yaml")):
        cs.store(group="schema/env", name=f.stem, node=BotEvadeEnvConfig, package="env")
    for name in policy_names():
        target = OmegaConf.load(CONF / "policy" / f"{name}.yaml")._target_
        cs.store(group="schema/policy", name=name, node=policy_schema(target), package="policy")


register_configs()


def make_policy(cfg, num_envs: int, generator: torch.Generator):
    """A function observation [N, 10|11] -> continuous action [N, 3] (x, y, wait): the ``_target_`` of a
    ``conf/policy`` node (:mod:`cellworld.policies`) with its options, for ``num_envs`` arenas, drawing from
    ``generator``."""
    return instantiate(cfg, _partial_=True)(num_envs=num_envs, generator=generator)


def policy_label(cfg) -> str:
    """A policy node's name in the progress bar and the console: its builder's (``cautious_policy``)."""
    return str(cfg["_target_"]).rsplit(".", 1)[-1]


def run(cfg: DictConfig, out_dir: pathlib.Path) -> dict:
    torch.set_num_threads(int(cfg.num_threads))
    env_opts = OmegaConf.to_container(cfg.env, resolve=True)
    if env_opts.get("action") == "discrete":
        raise ValueError("the demo policies use continuous (x, y, wait) actions; keep env.action=continuous")
    env = instantiate(cfg.env, num_envs=int(cfg.num_envs), device=cfg.device,  # env._target_: BotEvadeEnv
                      compile_engine=bool(cfg.compile_engine))
    env.set_seed(int(cfg.seed))
    policy = make_policy(cfg.policy, env.num_envs, torch.Generator().manual_seed(int(cfg.seed)))
    td = env.reset()
    frames = [env.render(0, show_visibility=cfg.show_visibility)] if cfg.gif else []
    recording = bool(cfg.gif)
    ep_steps = torch.zeros(env.num_envs, dtype=torch.long)
    ep_visible = torch.zeros(env.num_envs, dtype=torch.long)
    episodes: list[dict] = []
    bar = tqdm(total=int(cfg.episodes), desc=f"demo {policy_label(cfg.policy)}", unit="ep", mininterval=1.0)
    start = time.perf_counter()
    env_steps = 0
    while len(episodes) < int(cfg.episodes):
        td["action"] = policy(td["observation"])
        out, td = env.step_and_maybe_reset(td)
        nxt = out["next"]
        env_steps += env.num_envs
        ep_steps += 1
        ep_visible += nxt["predator_visible"].squeeze(-1).long().cpu()
        if recording:
            frames.append(env.render(0, show_visibility=cfg.show_visibility))
        done = nxt["done"].squeeze(-1).cpu()
        for i in torch.nonzero(done).squeeze(-1).tolist():
            if len(episodes) < int(cfg.episodes):
                episodes.append({"env": i, "steps": int(ep_steps[i]), "puffs": int(nxt["puff_count"][i]),
                                 "goal": bool(nxt["goal_reached"][i]), "success": bool(nxt["success"][i]),
                                 "predator_visible_share": float(ep_visible[i]) / max(int(ep_steps[i]), 1)})
                bar.update(1)
                bar.set_postfix(success=f"{sum(e['success'] for e in episodes) / len(episodes):.2f}",
                                puffs=f"{sum(e['puffs'] for e in episodes) / len(episodes):.1f}", refresh=False)
            if i == 0:
                recording = False
        ep_steps[done] = 0
        ep_visible[done] = 0
    bar.close()
    seconds = time.perf_counter() - start
    n = len(episodes)
    summary = {
        "policy": OmegaConf.to_container(cfg.policy), "env": env_opts, "seed": int(cfg.seed),
        "num_envs": env.num_envs, "episodes": n,
        "success_rate": sum(e["success"] for e in episodes) / n,
        "goal_rate": sum(e["goal"] for e in episodes) / n,
        "puffs_per_episode": sum(e["puffs"] for e in episodes) / n,
        "mean_steps": sum(e["steps"] for e in episodes) / n,
        "predator_visible_share": sum(e["predator_visible_share"] for e in episodes) / n,
        "env_steps": env_steps, "seconds": seconds, "env_steps_per_s": env_steps / seconds,
        "per_episode": episodes,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    if frames:
        write_video(frames, out_dir / "episode.gif", fps=8)
        from PIL import Image
        Image.fromarray(frames[min(len(frames) - 1, 5)]).save(out_dir / "arena.png")
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="demo")
def main(cfg: DictConfig) -> None:
    out_dir = pathlib.Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    s = run(cfg, out_dir)
    print(f"{s['episodes']} episodes of policy '{policy_label(cfg.policy)}': success {s['success_rate']:.2f}, "
          f"goal {s['goal_rate']:.2f}, puffs/episode {s['puffs_per_episode']:.1f}, steps {s['mean_steps']:.1f}, "
          f"predator visible {s['predator_visible_share']:.2f} ({s['env_steps_per_s']:.0f} env steps/s)")
    print(describe_dir(out_dir))


if __name__ == "__main__":
    main()
