"""Start-up: validate the resolved config, and build the envs, the agent and the replay buffer from it."""
from __future__ import annotations

import torch
from torchrl.envs import TransformedEnv

from cellworld import BotEvadeConfig, BotEvadeEnv
from replay import BUFFER_KINDS, AddIntrinsicReward, SMiRLTransform, make_replay_buffer

from .agents import AGENTS

INTRINSIC = ("none", "smirl", "smirl_latent")
VALUES = ("td", "variance_penalized")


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

    BotEvadeConfig.from_kwargs(**cfg["env"])  # unknown or invalid env options
    name = cfg["agent"]["name"]
    need(name in AGENTS, f"unknown agent {name!r} (available: {', '.join(AGENTS)})")
    agent = AGENTS[name]
    action = cfg["env"].get("action", "continuous")
    need(action == agent.action_space,
         f"agent {name} acts in the {agent.action_space} action space; use env.action={agent.action_space}")
    need(cfg["buffer"]["kind"] in BUFFER_KINDS, f"buffer.kind must be one of {BUFFER_KINDS}")
    need(cfg["buffer"]["kind"] in agent.buffers,
         f"agent {name} supports buffer={'|'.join(agent.buffers)}, not {cfg['buffer']['kind']!r}"
         + (" (behaviour cloning has no TD error for PER and no reward for TISB)" if name == "bc" else ""))
    need(cfg["value"]["name"] in VALUES, f"value.name must be one of {VALUES}")
    need(cfg["value"]["name"] in agent.values,
         f"agent {name} supports value={'|'.join(agent.values)}, not {cfg['value']['name']!r}"
         + (" (torchrl's SACLoss takes the min over its Q ensemble before the value estimator, so the variance "
            "penalty cannot be swapped in; use agent=dqn or agent=tdmpc2)" if name == "sac" else ""))
    need(cfg["intrinsic"]["name"] in INTRINSIC, f"intrinsic.name must be one of {INTRINSIC}")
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
    """The batched BotEvade env (with the SMiRL transform when ``intrinsic.name == "smirl"``).

    The env's reward stays the task reward; SMiRL's bonus travels under ``("next", "smirl_bonus")`` and is added
    to the sampled rewards by the replay buffer (:func:`make_buffer`), so TISB never reads a bonus as a puff."""
    env = BotEvadeEnv(num_envs=num_envs, device=device, **{**env_cfg, **overrides})
    if intrinsic is not None and intrinsic["name"] == "smirl":
        opts = {k: v for k, v in intrinsic.items() if k not in ("name", "mode")}
        return TransformedEnv(env, SMiRLTransform(mode="none", **opts))
    return env


def base_env(env):
    return env.base_env if isinstance(env, TransformedEnv) else env


def make_agent(cfg: dict, env, device):
    """The agent named by ``agent.name`` (:data:`training.agents.AGENTS`), sized from ``env``'s specs."""
    return AGENTS[cfg["agent"]["name"]].from_config({**cfg, "discount": resolve_discount(cfg)}, env, device)


def make_buffer(cfg: dict, slice_len: int, device, planned_updates: int | None = None):
    """The replay buffer of ``buffer`` (+ SMiRL's sample-time bonus). PER's ``beta_steps: null`` becomes
    ``planned_updates`` (β advances once per update, so it reaches ``beta_end`` at the run's last update)."""
    b = cfg["buffer"]
    options = dict(b.get("options", {}))
    if isinstance(options.get("amplified_key"), list):  # YAML lists → TensorDict nested keys
        options["amplified_key"] = tuple(options["amplified_key"])
    if b["kind"] == "per" and options.get("beta_steps") is None:
        options["beta_steps"] = max(1, int(planned_updates or 1))
    rb = make_replay_buffer(b["kind"], int(cfg["buffer_capacity"]), int(cfg["batch_size"]), slice_len,
                            device=device, seed=int(cfg["seed"]) + 3, **options)
    if cfg["intrinsic"]["name"] == "smirl":  # after TISB's amplifier: puffs are amplified, the bonus is not
        keys = [("next", "reward")] + ([options["amplified_key"]] if options.get("amplified_key") else [])
        rb.append_transform(AddIntrinsicReward(("next", "smirl_bonus"), keys, mode=cfg["intrinsic"].get("mode", "bonus")))
    return rb


def default_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_dataset(cfg: dict, device):
    """The offline dataset of ``data.paths`` (null: the shipped mouse episodes) in the env's observation layout."""
    from replay.offline import build_offline_dataset

    paths = cfg["data"].get("paths")
    return build_offline_dataset(paths, observation=cfg["env"].get("observation", "paper10"),
                                 world=cfg["env"].get("world", "21_05"), device=device)
