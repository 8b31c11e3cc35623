"""Start-up: validate the resolved config, and build the envs, the agent and the replay buffer from it."""
from __future__ import annotations

import torch
from torchrl.envs import TransformedEnv

from cellworld import BotEvadeConfig, BotEvadeEnv
from replay import BUFFER_KINDS, SMiRLTransform, make_replay_buffer

from .tdmpc2_agent import TDMPC2Agent

INTRINSIC = ("none", "smirl", "smirl_latent")
VALUES = ("td", "variance_penalized")


def discount_heuristic(episode_length: int, denom: float = 5, lo: float = 0.95, hi: float = 0.995) -> float:
    """TD-MPC2's γ = clip((T/denom − 1)/(T/denom), lo, hi): 300 steps → 0.9833."""
    frac = episode_length / denom
    return float(min(max((frac - 1) / frac, lo), hi))


def validate(cfg: dict) -> None:
    """Fail at start-up, with a clear message, on configs that would crash or mislead mid-run."""
    def need(cond, msg):
        if not cond:
            raise ValueError(f"bad config: {msg}")

    BotEvadeConfig.from_kwargs(**cfg["env"])  # unknown or invalid env options
    need(cfg["env"].get("action", "continuous") == "continuous",
         "TD-MPC2 acts in the continuous (x, y, wait) space; use env.action=continuous")
    need(cfg["agent"]["name"] == "tdmpc2", f"unknown agent {cfg['agent']['name']!r} (available: tdmpc2)")
    need(cfg["buffer"]["kind"] in BUFFER_KINDS, f"buffer.kind must be one of {BUFFER_KINDS}")
    need(cfg["value"]["name"] in VALUES, f"value.name must be one of {VALUES}")
    need(cfg["intrinsic"]["name"] in INTRINSIC, f"intrinsic.name must be one of {INTRINSIC}")
    targets = cfg["buffer"].get("amplify_targets", "both")
    need(targets in ("both", "reward", "td_target"), "buffer.amplify_targets must be both, reward or td_target")
    need(targets == "both" or cfg["buffer"].get("options", {}).get("amplified_key") is not None,
         "buffer.amplify_targets=reward|td_target needs buffer.options.amplified_key (e.g. [next, reward_amplified])"
         " so that the raw reward stays available to the other loss")
    frac = cfg["buffer"].get("options", {}).get("fraction")
    need(frac is None or 0.0 <= float(frac) <= 1.0, f"buffer.options.fraction must be in [0, 1], got {frac}")
    for key in ("total_steps", "num_envs", "batch_size", "segment_len"):
        need(int(cfg[key]) >= 1, f"{key} must be >= 1, got {cfg[key]}")
    need(float(cfg["utd_ratio"]) > 0, f"utd_ratio must be > 0, got {cfg['utd_ratio']}")
    need(int(cfg["buffer_capacity"]) >= int(cfg["segment_len"]),
         f"buffer_capacity ({cfg['buffer_capacity']}) must hold at least one segment ({cfg['segment_len']})")
    horizon = int(cfg["agent"]["horizon"])
    need(1 <= horizon <= int(cfg["segment_len"]), f"agent.horizon must be in [1, segment_len], got {horizon}")
    lat, simnorm = int(cfg["model"]["latent_dim"]), int(cfg["model"].get("simnorm_dim", 8))
    need(lat % simnorm == 0, f"model.latent_dim ({lat}) must be divisible by model.simnorm_dim ({simnorm})")
    pl = cfg["agent"]["planner"]
    need(0 <= int(pl["num_pi_trajs"]) < int(pl["num_samples"]),
         "agent.planner.num_pi_trajs must be smaller than agent.planner.num_samples")
    need(1 <= int(pl["num_elites"]) <= int(pl["num_samples"]),
         "agent.planner.num_elites must be in [1, agent.planner.num_samples]")
    need(int(cfg["eval"]["episodes"]) >= 1 and int(cfg["eval"]["num_envs"]) >= 1, "eval.episodes/num_envs >= 1")


def make_env(env_cfg: dict, num_envs: int, device, intrinsic: dict | None = None, **overrides):
    """The batched BotEvade env (with the SMiRL transform when ``intrinsic.name == "smirl"``)."""
    env = BotEvadeEnv(num_envs=num_envs, device=device, **{**env_cfg, **overrides})
    if intrinsic is not None and intrinsic["name"] == "smirl":
        opts = {k: v for k, v in intrinsic.items() if k != "name"}
        return TransformedEnv(env, SMiRLTransform(**opts))
    return env


def base_env(env):
    return env.base_env if isinstance(env, TransformedEnv) else env


def make_agent(cfg: dict, env, device) -> TDMPC2Agent:
    obs_dim = env.observation_spec["observation"].shape[-1]
    spec = env.action_spec
    intrinsic = cfg["intrinsic"]
    amplified = cfg["buffer"].get("options", {}).get("amplified_key")
    amplified = tuple(amplified) if isinstance(amplified, list) else amplified
    tisb_targets = cfg["buffer"].get("amplify_targets", "both")  # which losses see the amplified rewards
    raw, amp = ("next", "reward"), amplified or ("next", "reward")
    reward_key = amp if tisb_targets in ("both", "reward") else raw
    target_key = amp if tisb_targets in ("both", "td_target") else raw
    discount = cfg["discount"] if cfg.get("discount") is not None else discount_heuristic(cfg["env"]["max_steps"])
    return TDMPC2Agent(obs_dim, spec.space.low[0], spec.space.high[0], cfg["model"], cfg["agent"],
                       cfg["value"], discount,
                       surprise_coef=float(intrinsic.get("coef", 0.0)) if intrinsic["name"] == "smirl_latent"
                       else 0.0,
                       surprise_target=intrinsic.get("target", "next"), reward_key=reward_key,
                       target_reward_key=target_key, device=device, seed=int(cfg["seed"]))


def make_buffer(cfg: dict, slice_len: int, device):
    b = cfg["buffer"]
    options = dict(b.get("options", {}))
    if isinstance(options.get("amplified_key"), list):  # YAML lists → TensorDict nested keys
        options["amplified_key"] = tuple(options["amplified_key"])
    return make_replay_buffer(b["kind"], int(cfg["buffer_capacity"]), int(cfg["batch_size"]), slice_len,
                              device=device, seed=int(cfg["seed"]) + 3, **options)


def default_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)
