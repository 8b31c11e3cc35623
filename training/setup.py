"""Start-up: validate the resolved config, and build the envs, the agent and the replay buffer from it.

Every component is built from its config node with ``hydra.utils.instantiate`` (its ``_target_``; the schemas in
:mod:`training.configs` have typed its options when the config was composed). The discriminators ``agent.name``,
``buffer.kind``, ``value.name`` and ``intrinsic.name`` are labels for the cross-component checks of
:func:`validate` and are not passed to the components.
"""
from __future__ import annotations

import torch
from hydra.utils import get_class, instantiate
from torchrl.envs import TransformedEnv

from cellworld import BotEvadeConfig

from .agents.base import RunContext
from .targets import check_targets

LABELS = ("name", "kind", "amplify_targets")  # config keys that describe a component instead of configuring it


def bind(node: dict):
    """A component node's ``_target_`` with its options bound (``instantiate(..., _partial_=True)``; its
    :data:`LABELS` left out, nested nodes as plain containers), once :func:`~training.targets.check_targets` has
    found every ``_target_`` in it declared by the project's config tree."""
    check_targets(node)
    return instantiate({k: v for k, v in node.items() if k not in LABELS}, _convert_="all", _partial_=True)


def build(node: dict, **kwargs):
    """The component of a config node, called with the run's ``kwargs`` (objects such as the env or the device,
    passed as they are)."""
    return bind(node)(**kwargs)


def agent_class(cfg: dict) -> type:
    """The class ``agent._target_`` names (its ``buffers``, ``values``, ... are checked before it is built)."""
    check_targets(cfg["agent"], "agent")
    return get_class(cfg["agent"]["_target_"])


def discount_heuristic(episode_length: int, denom: float = 5, lo: float = 0.95, hi: float = 0.995) -> float:
    """TD-MPC2's γ = clip((T/denom − 1)/(T/denom), lo, hi): 300 steps → 0.9833."""
    frac = episode_length / denom
    return float(min(max((frac - 1) / frac, lo), hi))


def resolve_discount(cfg: dict) -> float:
    """``discount``, or TD-MPC2's heuristic from ``env.max_steps`` when it is null."""
    return float(cfg["discount"]) if cfg.get("discount") is not None else discount_heuristic(cfg["env"]["max_steps"])


def validate(cfg: dict) -> None:
    """Fail at start-up, with a clear message, on configs that would crash or mislead mid-run."""
    def need(cond, msg):
        if not cond:
            raise ValueError(f"bad config: {msg}")

    BotEvadeConfig.from_kwargs(**{k: v for k, v in cfg["env"].items() if k != "_target_"})  # invalid env values
    name, agent = cfg["agent"]["name"], agent_class(cfg)
    need(name == agent.name, f"unknown agent {name!r}: agent._target_ {cfg['agent']['_target_']} is agent "
                             f"{agent.name!r} (choose an agent with agent=<name>)")
    action = cfg["env"].get("action", "continuous")
    need(action == agent.action_space,
         f"agent {name} acts in the {agent.action_space} action space; use env.action={agent.action_space}")
    need(cfg["buffer"]["kind"] in agent.buffers,
         f"agent {name} supports buffer={'|'.join(agent.buffers)}, not {cfg['buffer']['kind']!r}"
         + (" (behaviour cloning has no TD error for PER and no reward for TISB)" if name == "bc" else ""))
    need(cfg["value"]["name"] in agent.values,
         f"agent {name} supports value={'|'.join(agent.values)}, not {cfg['value']['name']!r}"
         + (" (torchrl's SACLoss takes the min over its Q ensemble before the value estimator, so the variance "
            "penalty cannot be swapped in; use agent=dqn or agent=tdmpc2)" if name == "sac" else ""))
    need(cfg["intrinsic"]["name"] in agent.intrinsics,
         f"agent {name} supports intrinsic={'|'.join(agent.intrinsics)}, not {cfg['intrinsic']['name']!r}"
         " (smirl_latent needs TD-MPC2's latent model; offline data cannot take an env transform)")
    targets = cfg["buffer"].get("amplify_targets", "both")
    need(targets in ("both", "reward", "td_target"), "buffer.amplify_targets must be both, reward or td_target")
    need(targets == "both" or name == "tdmpc2",
         f"buffer.amplify_targets={targets} separates TD-MPC2's reward and value losses; agent {name} has one target")
    need(targets == "both" or cfg["buffer"].get("options", {}).get("amplified_key") is not None,
         "buffer.amplify_targets=reward|td_target needs buffer.options.amplified_key (e.g. [next, reward_amplified])"
         " so that the raw reward stays available to the other loss")
    frac = cfg["buffer"].get("options", {}).get("fraction")
    need(frac is None or 0.0 <= float(frac) <= 1.0, f"buffer.options.fraction must be in [0, 1], got {frac}")
    for key in ("total_steps", "num_envs", "batch_size", "segment_len"):
        need(int(cfg[key]) >= 1, f"{key} must be >= 1, got {cfg[key]}")
    need(float(cfg["utd_ratio"]) > 0, f"utd_ratio must be > 0, got {cfg['utd_ratio']}")
    need(agent.offline or int(cfg["buffer_capacity"]) >= int(cfg["segment_len"]),
         f"buffer_capacity ({cfg['buffer_capacity']}) must hold at least one segment ({cfg['segment_len']})")
    need(not agent.offline or cfg.get("data") is not None,
         f"agent {name} learns offline: choose a dataset, e.g. data=mice (data.paths=[<episode files or folders>])")
    ev = cfg["eval"]
    need(int(ev["episodes"]) >= 1 and (ev.get("num_envs") is None or int(ev["num_envs"]) >= 1),
         "eval.episodes >= 1 and eval.num_envs >= 1 (or null: one env per episode)")
    if hasattr(agent, "validate"):
        agent.validate(cfg, need)


def make_env(env_cfg: dict, num_envs: int, device, intrinsic: dict | None = None, **overrides):
    """The batched BotEvade env of ``env`` (its ``_target_``), with the intrinsic reward's env transform if it has
    one (SMiRL: the reward stays the task reward; the bonus travels under ``("next", "smirl_bonus")`` and is added
    to the sampled rewards by the replay buffer, :func:`make_buffer`, so TISB never reads a bonus as a puff)."""
    env = build(env_cfg, num_envs=num_envs, device=device, **overrides)
    transform = build(intrinsic).env_transform() if intrinsic is not None else None
    return env if transform is None else TransformedEnv(env, transform)


def base_env(env):
    return env.base_env if isinstance(env, TransformedEnv) else env


def reward_keys(cfg: dict) -> tuple[tuple, tuple]:
    """(reward-model key, TD-target reward key): TISB's ``amplified_key`` where ``buffer.amplify_targets`` sends it
    (both | reward | td_target), else the raw ``("next", "reward")``."""
    amplified = cfg["buffer"].get("options", {}).get("amplified_key")
    raw = ("next", "reward")
    amp = tuple(amplified) if amplified else raw
    targets = cfg["buffer"].get("amplify_targets", "both")
    return (amp if targets in ("both", "reward") else raw), (amp if targets in ("both", "td_target") else raw)


def make_agent(cfg: dict, env, device):
    """The agent of ``agent._target_``, sized from ``env``'s specs, with the run's :class:`RunContext`."""
    reward_key, target_reward_key = reward_keys(cfg)
    run = RunContext(discount=resolve_discount(cfg), seed=int(cfg["seed"]), device=torch.device(device),
                     total_steps=int(cfg["total_steps"]), value=build(cfg["value"]), intrinsic=build(cfg["intrinsic"]),
                     model=bind(cfg["model"]), reward_key=reward_key,
                     target_reward_key=target_reward_key)
    return build(cfg["agent"], env=env, run=run)


def make_buffer(cfg: dict, slice_len: int, device, planned_updates: int | None = None):
    """The replay buffer of ``buffer``: its ``_target_`` called with ``buffer.options`` and the run's sizes, then
    the intrinsic reward's replay transform (after TISB's amplifier: puffs are amplified, the bonus is not). PER's
    ``beta_steps: null`` becomes ``planned_updates`` (β advances once per update, so it reaches ``beta_end`` at the
    run's last update)."""
    b = cfg["buffer"]
    options = dict(b.get("options", {}))
    if "beta_steps" in options and options["beta_steps"] is None:
        options["beta_steps"] = max(1, int(planned_updates or 1))
    rb = build({"_target_": b["_target_"], **options}, capacity=int(cfg["buffer_capacity"]),
               batch_size=int(cfg["batch_size"]), slice_len=slice_len, device=device, seed=int(cfg["seed"]) + 3)
    keys = [("next", "reward")] + ([tuple(options["amplified_key"])] if options.get("amplified_key") else [])
    transform = build(cfg["intrinsic"]).replay_transform(keys)
    if transform is not None:
        rb.append_transform(transform)
    return rb


def default_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_dataset(cfg: dict, device):
    """The offline dataset of ``data`` (its ``_target_``, e.g. ``data.paths``; null: the shipped mouse episodes) in
    the env's observation layout and world."""
    return build(cfg["data"], observation=cfg["env"].get("observation", "paper10"),
                 world=cfg["env"].get("world", "21_05"), device=device)
