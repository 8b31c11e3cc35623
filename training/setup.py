"""Start-up: build the envs, the agent and the replay buffer from the resolved config.

Every component is built by :func:`build` — the one place where config nodes become objects
(``hydra.utils.instantiate``, nested ``_target_`` nodes included; the schemas of :mod:`training.configs` typed
their options when the config was composed). The run adds only what the run knows (the env's sizes, the
device, seeds, the discount); the agent binds the world model and γ to a ``_partial_`` value node. Which parts
go together is checked by the agent on the built objects (:meth:`training.agents.base.TorchRLAgent.check_buffer`),
not on option names.
"""
from __future__ import annotations

import torch
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from torchrl.envs import TransformedEnv

from replay import sampled_reward_keys

from .agents.base import RunContext
from .intrinsic import NoIntrinsic
from .targets import check_targets


def build(node: dict | None, group: str, **run):
    """The object of config group ``group``'s node (``None`` for an empty node): its ``_target_`` called with its
    options and the run's values ``run`` (merged into the node: ``storage={"device": "cpu"}`` reaches the nested
    storage node). A ``_target_`` the project does not declare under ``group`` is refused
    (:func:`training.targets.check_targets`)."""
    if not node:
        return None
    check_targets(node, group)  # every _target_ in it is one the config tree declares there, before anything is called
    try:
        return instantiate(node, _convert_="all", **run)
    except InstantiationException as e:   # the component's own error (its reason), not Hydra's wrapper
        if isinstance(e.__cause__, (ValueError, TypeError)):
            raise e.__cause__ from None
        if _out_of_memory(e.__cause__):
            raise ValueError(f"{group}: building {node.get('_target_')} needs more memory than there is "
                             f"({type(e.__cause__).__name__}); its sizes are too large for this machine") from None
        raise
    except (MemoryError, RuntimeError) as e:   # an allocation of a built component, past instantiate's wrapper
        if not _out_of_memory(e):
            raise
        raise ValueError(f"{group}: building {node.get('_target_')} needs more memory than there is "
                         f"({type(e).__name__}); its sizes are too large for this machine") from None


def _out_of_memory(e) -> bool:
    return isinstance(e, MemoryError) or (isinstance(e, RuntimeError) and "alloc" in str(e).lower())


def discount_heuristic(episode_length: int, denom: float = 5, lo: float = 0.95, hi: float = 0.995) -> float:
    """TD-MPC2's γ = clip((T/denom − 1)/(T/denom), lo, hi): 300 steps → 0.9833."""
    frac = episode_length / denom
    return float(min(max((frac - 1) / frac, lo), hi))


def resolve_discount(cfg: dict) -> float:
    """``discount``, or TD-MPC2's heuristic from ``env.max_steps`` when it is null."""
    return float(cfg["discount"]) if cfg.get("discount") is not None else discount_heuristic(cfg["env"]["max_steps"])


#: top-level keys of an earlier config layout: a run directory holding them was made by an older micebench
OLD_LAYOUT = (("buffer", "options"), ("buffer", "kind"), ("value", "name"), ("intrinsic", "name"), ("agent", "name"))


#: key → (least, greatest) value of the run's counts and sizes (the paper's runs: 100k steps, 8 envs, batch 128)
RANGES = {"total_steps": (1, 10 ** 10), "num_envs": (1, 4096), "members": (1, 1024), "batch_size": (1, 65536),
          "segment_len": (1, 10 ** 6),
          "buffer_capacity": (1, 10 ** 9), "log_every": (1, 10 ** 10), "eval.every": (1, 10 ** 10),
          "checkpoint.every": (1, 10 ** 10), "eval.episodes": (1, 10 ** 6), "eval.validation_episodes": (1, 10 ** 6),
          "eval.num_envs": (1, 4096), "seed_steps": (0, 10 ** 10), "pretrain_updates": (0, 10 ** 10)}


def _value(cfg: dict, key: str):
    node = cfg
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def check_run(cfg: dict) -> None:
    """Fail at start-up, before anything is written, with the key, the value and the allowed range, on run sizes
    that would crash or mislead mid-run (:data:`RANGES`; ``discount`` in (0, 1], ``time_limit_s`` > 0, ``utd_ratio``
    in (0, 1000]; null where the key allows it). The components check their own options when they are built."""
    import math

    def need(cond, msg):
        if not cond:
            raise ValueError(f"bad config: {msg}")

    old = [".".join(k) for k in OLD_LAYOUT if isinstance(cfg.get(k[0]), dict) and k[1] in cfg[k[0]]]
    need(not old, f"this config has keys of an earlier layout ({', '.join(old)}): a run directory made before the "
                  "buffer, value and agent nodes named their classes (docs/TRAINING.md, Config layout); finish it "
                  "with the micebench version that started it, or start a new run")
    for key in ("total_steps", "num_envs", "batch_size", "segment_len"):   # the message of the common mistake
        need(int(cfg[key]) >= 1, f"{key} must be >= 1, got {cfg[key]}")
    for key, (lo, hi) in RANGES.items():
        v = _value(cfg, key)
        if v is None and key in ("seed_steps", "pretrain_updates", "eval.num_envs", "members"):  # members: absent
            continue                                                                            # from older runs
        need(isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi,
             f"{key}={v!r} is outside its allowed range: an integer in [{lo}, {hi:,}]")
    for key, lo, hi, closed in (("utd_ratio", 0, 1000, True), ("discount", 0, 1, True), ("time_limit_s", 0, math.inf, False)):
        v = cfg.get(key)
        if v is None and key != "utd_ratio":
            continue
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo < v and (
            v <= hi if closed else v < hi)
        need(ok, f"{key}={v!r} is outside its allowed range: a finite number in ({lo}, {hi:g}{']' if closed else ')'}"
                 + (" or null" if key != "utd_ratio" else ""))
    ev = cfg["eval"]
    need(int(ev["validation_seed"]) != int(ev["seed"]),
         f"eval.validation_seed ({ev['validation_seed']}) must differ from eval.seed: the reported episodes are held "
         "out from the best-checkpoint selection")


def make_intrinsic(cfg: dict):
    """The run's intrinsic reward (:mod:`training.intrinsic`), built once from ``intrinsic`` and handed to
    :func:`make_env` (its env transform), :func:`make_agent` (its latent surprise), :func:`make_buffer` (its
    replay transform) and the segment writer (its ``replay_keys``), so every part reads the same options."""
    return build(cfg.get("intrinsic"), "intrinsic") or NoIntrinsic()


#: what every intrinsic reward has (:mod:`training.intrinsic`)
INTRINSIC_PARTS = ("env_transform", "replay_keys", "replay_transform", "surprise_coef", "surprise_target")


def _built(intrinsic, who: str):
    """``intrinsic`` if it is a built reward; a config node (or anything else) is refused with what to pass."""
    missing = [a for a in INTRINSIC_PARTS if not hasattr(intrinsic, a)]
    if missing:
        raise TypeError(f"{who}: intrinsic must be the run's built reward (training.setup.make_intrinsic(cfg)), "
                        f"got a {type(intrinsic).__name__} without {', '.join(missing)}")
    return intrinsic


def make_env(env_cfg: dict, num_envs: int, device, intrinsic, **overrides):
    """The batched BotEvade env of ``env`` (its ``_target_``), with the intrinsic reward's env transform if it has
    one (SMiRL: the reward stays the task reward; the bonus travels under ``("next", "smirl_bonus")`` and is added
    to the sampled rewards by the replay buffer, :func:`make_buffer`, so TISB never reads a bonus as a puff).
    ``intrinsic``: the run's reward of :func:`make_intrinsic` (each env gets a transform of its own: the density is
    per env)."""
    intrinsic = _built(intrinsic, "make_env")
    env = build(env_cfg, "env", num_envs=num_envs, device=device, **overrides)
    transform = intrinsic.env_transform()
    return env if transform is None else TransformedEnv(env, transform)


def base_env(env):
    return env.base_env if isinstance(env, TransformedEnv) else env


def make_agent(cfg: dict, env, device, intrinsic):
    """The agent of ``agent._target_``, sized from ``env``'s specs, with the run's :class:`RunContext`
    (``intrinsic``: the run's reward of :func:`make_intrinsic`, the one its env and buffer were given)."""
    run = RunContext(discount=resolve_discount(cfg), seed=int(cfg["seed"]), device=torch.device(device),
                     total_steps=int(cfg["total_steps"]), value=build(cfg.get("value"), "value"),
                     intrinsic=_built(intrinsic, "make_agent"), model=build(cfg.get("model"), "model", _partial_=True),
                     offline_data=cfg.get("data") is not None)
    return build(cfg["agent"], "agent", env=env, run=run)


def make_buffer(cfg: dict, device, intrinsic, capacity: int | None = None):
    """The replay buffer of ``buffer`` (its storage, sampler and transform nodes), then ``intrinsic``'s (the run's
    reward of :func:`make_intrinsic`) replay transform over every reward a sample carries
    (:func:`replay.sampled_reward_keys`: after TISB's amplifier, so puffs are amplified and the bonus is not).
    ``capacity`` replaces ``buffer.storage.max_size`` (offline: the dataset's size)."""
    intrinsic = _built(intrinsic, "make_buffer")
    storage = {"device": str(device)} | ({"max_size": int(capacity)} if capacity is not None else {})
    rb = build(cfg["buffer"], "buffer", storage=storage, seed=int(cfg["seed"]) + 3)
    transform = intrinsic.replay_transform(sampled_reward_keys(rb))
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
    return build(cfg["data"], "data", observation=cfg["env"].get("observation", "paper10"),
                 world=cfg["env"].get("world", "21_05"), device=device)
