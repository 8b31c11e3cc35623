"""Config schemas, derived from the signatures of the classes the configs build, and the start-up plugin hook.

A component's signature is its schema: :func:`schema_of` turns a class's (or function's) keyword parameters —
their types and defaults — into a dataclass, so an option and its default are written once, in the class.
Each ``conf/<group>/<option>.yaml`` extends its schema through its defaults list (``- base_<option>`` then
``- _self_``), so a key the class does not take, a value of the wrong type or a choice outside a ``Literal``
fails when Hydra composes (``buffer.sampler.fractoin=0.5``, ``buffer.sampler.mode=poool``, ``num_envs=2.5``).
The YAML files set only what differs from the signature's defaults.

Nested nodes are built as they are written: a buffer node names its ``storage``, ``sampler`` and ``transform``
(torchrl's ``ReplayBuffer(storage=, sampler=, transform=)``), a value node names its estimator class with
``_partial_: true`` (the agent binds the world model and γ), and :func:`training.setup.build` instantiates them
in one place.

Plugins (``docs/EXTENDING.md``): ``plugins=[mypkg]`` on the command line imports ``mypkg`` before Hydra composes
(:func:`load_plugins`, called by the entry points), so it can :func:`register` schemas of its own; its YAML files
come from ``hydra.searchpath=[file://<folder>]``.
"""
from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import sys
import types
import typing
from typing import Any, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING
from torchrl.data import LazyTensorStorage

from cellworld.config import BotEvadeEnvConfig
from losses import TDMPC2Loss, VariancePenalizedTarget, VariancePenalizedTD0Estimator
from modules import MPPIPlanner
from modules.world_model import ModelConfig
from replay import NegativeRewardAmplifier, PrioritizedWindowSampler, TISBSampler, WindowSampler
from replay.offline import OfflineDataConfig

from .agents import BCAgent, CQLAgent, DQNAgent, IQLAgent, SACAgent, TDMPC2Agent
from .intrinsic import LatentSurprise, NoIntrinsic, SMiRL
from .logger import LoggerConfig

_PRIMITIVE = (int, float, bool, str)
_CHOICES: dict[tuple, type] = {}


def _choices(values: tuple) -> type:
    """A ``Literal`` of strings as an Enum OmegaConf checks (one Enum per set of choices)."""
    if values not in _CHOICES:
        _CHOICES[values] = enum.Enum("Choice_" + "_".join(values), {v: v for v in values}, type=str)
    return _CHOICES[values]


def field_type(hint) -> Any:
    """The OmegaConf type of an annotation: primitives, ``Optional``, ``List``, ``Literal`` of strings (an Enum),
    else ``Any`` (checked by the class itself)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in _PRIMITIVE:
        return hint
    if origin is typing.Literal and all(isinstance(a, str) and a.isidentifier() for a in args):
        return _choices(args)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        inner = field_type(rest[0]) if len(rest) == 1 else Any
        return Optional[inner] if inner is not Any and len(rest) < len(args) else inner
    if origin in (list, List) and args:
        inner = field_type(args[0])
        return List[inner] if inner is not Any else List[Any]
    return Any


def _parameters(component, inherit: bool) -> list[tuple[str, inspect.Parameter, dict]]:
    """(name, parameter, type hints) of ``component``'s signature (no ``self``); with ``inherit``, a class whose
    ``__init__`` takes ``**options`` gets the parameters of its base class's ``__init__`` after its own (a subclass
    that passes its options on: a plugin's loss or planner)."""
    fn = component.__init__ if inspect.isclass(component) else component
    hints = typing.get_type_hints(fn)
    params = list(inspect.signature(fn).parameters.items())[1 if inspect.isclass(component) else 0:]
    out = [(n, p, hints) for n, p in params]
    if inherit and inspect.isclass(component) and any(p.kind == p.VAR_KEYWORD for _, p in params):
        base = next(c for c in component.__mro__[1:] if "__init__" in vars(c))
        own = {n for n, _ in params}
        out += [(n, p, h) for n, p, h in _parameters(base, inherit) if n not in own]
    return out


def schema_of(component, target: str | None = None, *, exclude=(), partial: bool = False,
              inherit: bool = False) -> type:
    """A schema dataclass of ``component``'s keyword parameters (annotations → types, defaults → defaults,
    none → ``???``), with ``_target_`` (default: the component's import path) and ``_partial_`` when
    ``partial`` (the run binds ``exclude``, e.g. the world model and γ). ``inherit``: a subclass taking
    ``**options`` has its base class's options too (:func:`_parameters`)."""
    target = target or f"{component.__module__}.{component.__qualname__}"
    fields = [("_target_", str, target)] + ([("_partial_", bool, True)] if partial else [])
    for name, p, hints in _parameters(component, inherit):
        if name in exclude or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        kind = field_type(hints.get(name, Any))
        default = MISSING if p.default is p.empty else p.default
        if repr(default) == "<factory>":                    # a dataclass field's default_factory
            default = {f.name: f for f in dataclasses.fields(component)}[name].default_factory()
        if isinstance(default, (list, dict, tuple)):
            default = dataclasses.field(default_factory=lambda d=default: list(d) if isinstance(d, tuple) else d.copy())
        elif isinstance(default, str) and isinstance(kind, type) and issubclass(kind, enum.Enum):
            default = kind(default)
        fields.append((name, kind, default))
    schema = dataclasses.make_dataclass(f"{getattr(component, '__name__', 'Node')}Schema", fields)
    schema.__module__ = __name__
    return schema


def buffer_schema() -> type:
    """``WindowReplayBuffer(storage=, sampler=, transform=)``: the storage typed here, the sampler and the transform
    by their own groups' schemas (``conf/buffer/sampler/``, ``conf/buffer/transform/``)."""
    storage = schema_of(LazyTensorStorage, "torchrl.data.LazyTensorStorage")
    fields = [("_target_", str, "replay.WindowReplayBuffer"),
              ("storage", storage, dataclasses.field(default_factory=storage)),
              ("sampler", Any, MISSING),
              ("batch_size", int, MISSING),
              ("transform", Any, None)]
    schema = dataclasses.make_dataclass("WindowReplayBufferSchema", fields)
    schema.__module__ = __name__
    return schema


#: the parameters the run binds (not options of a config node): every agent's, those TD-MPC2's agent passes to its
#: loss and planner (training.agents.tdmpc2), those an agent passes to its value estimator
BOUND = {"agent": ("env", "run"),
         "loss": ("world_model", "discount", "surprise_coef", "surprise_target", "seed"),
         "planner": ("world_model", "discount", "horizon", "seed", "precision"),
         "value": ("world_model", "gamma", "generator", "value_network")}
_RUN = BOUND["agent"]
_LOSS = schema_of(TDMPC2Loss, "losses.TDMPC2Loss", partial=True, exclude=BOUND["loss"])
_PLANNER = schema_of(MPPIPlanner, "modules.MPPIPlanner", partial=True, exclude=BOUND["planner"])
_ESTIMATOR = BOUND["value"]

#: (group, option) → schema; ``conf/<group>/<file>.yaml`` lists ``base_<option>`` first in its defaults
SCHEMAS = {
    ("env", "botevade"): BotEvadeEnvConfig,
    ("model", "world_model"): schema_of(ModelConfig, "modules.ModelConfig", exclude=("obs_dim", "action_dim")),
    ("agent", "tdmpc2"): schema_of(TDMPC2Agent, exclude=_RUN),
    ("agent/loss", "tdmpc2"): _LOSS,
    ("agent/planner", "mppi"): _PLANNER,
    ("agent", "sac"): schema_of(SACAgent, exclude=_RUN),
    ("agent", "dqn"): schema_of(DQNAgent, exclude=_RUN),
    ("agent", "bc"): schema_of(BCAgent, exclude=_RUN),
    ("agent", "cql"): schema_of(CQLAgent, exclude=_RUN),
    ("agent", "iql"): schema_of(IQLAgent, exclude=_RUN),
    ("buffer", "buffer"): buffer_schema(),
    ("buffer/sampler", "window"): schema_of(WindowSampler),
    ("buffer/sampler", "prioritized"): schema_of(PrioritizedWindowSampler),
    ("buffer/sampler", "tisb"): schema_of(TISBSampler),
    ("buffer/transform", "amplify"): schema_of(NegativeRewardAmplifier, "replay.NegativeRewardAmplifier"),
    ("value", "variance_penalized"): schema_of(VariancePenalizedTarget, "losses.VariancePenalizedTarget",
                                               partial=True, exclude=_ESTIMATOR),
    ("value", "variance_penalized_q"): schema_of(VariancePenalizedTD0Estimator, "losses.VariancePenalizedTD0Estimator",
                                                 partial=True, exclude=_ESTIMATOR),
    ("intrinsic", "none"): schema_of(NoIntrinsic, "training.intrinsic.NoIntrinsic"),
    ("intrinsic", "smirl"): schema_of(SMiRL, "training.intrinsic.SMiRL"),
    ("intrinsic", "smirl_latent"): schema_of(LatentSurprise, "training.intrinsic.LatentSurprise"),
    ("logger", "logger"): LoggerConfig,
    ("data", "mice"): OfflineDataConfig,
}


@dataclasses.dataclass
class EvalSchema:
    every: int = MISSING              # env steps (updates for offline agents) between validation passes
    episodes: int = MISSING           # the reported evaluation (last and best checkpoint, at the end)
    validation_episodes: int = MISSING
    validation_seed: int = MISSING
    num_envs: Optional[int] = None    # None: one env per episode
    mpc: bool = True
    seed: int = MISSING


@dataclasses.dataclass
class CheckpointSchema:
    every: int = MISSING


@dataclasses.dataclass
class TrainSchema:
    """The top-level keys of ``conf/train.yaml`` (their values and comments are there): integer keys refuse
    non-integral values when Hydra composes (``num_envs=2.5``), with the key named."""

    defaults: List[Any] = dataclasses.field(default_factory=list)
    experiment_name: str = MISSING
    seed: int = MISSING
    resume: bool = True
    device: str = "cpu"
    num_threads: int = 1
    num_envs: int = MISSING
    total_steps: int = MISSING
    seed_steps: Optional[int] = None
    pretrain_updates: Optional[int] = None
    utd_ratio: float = MISSING
    batch_size: int = MISSING
    buffer_capacity: int = MISSING
    segment_len: int = MISSING
    discount: Optional[float] = None
    log_every: int = MISSING
    time_limit_s: Optional[float] = None
    progress: bool = True
    plugins: List[str] = dataclasses.field(default_factory=list)   # modules imported before composition
    eval: EvalSchema = dataclasses.field(default_factory=EvalSchema)
    checkpoint: CheckpointSchema = dataclasses.field(default_factory=CheckpointSchema)
    env: Any = None
    agent: Any = None
    model: Any = None
    buffer: Any = None
    value: Any = None
    intrinsic: Any = None
    logger: Any = None
    data: Any = None
    preset: Any = None
    experiment: Any = None
    debug: Any = None


def register(schemas: dict) -> None:
    """Store ``{(group, option): schema}`` as ``<group>/base_<option>`` in Hydra's ConfigStore (a plugin calls it
    with its own, at import)."""
    cs = ConfigStore.instance()
    for (group, option), node in schemas.items():
        cs.store(group=group, name=f"base_{option}", node=node)


def register_configs(schemas: dict | None = None) -> None:
    """Register :data:`SCHEMAS` (or ``schemas``) and the top-level ``base_train``."""
    register(SCHEMAS if schemas is None else schemas)
    if schemas is None:
        ConfigStore.instance().store(name="base_train", node=TrainSchema)


#: old override spellings → the new ones (refused before composition, with the new spelling)
RENAMED = {
    "buffer.options.amplification": "buffer.transform.factor",
    "buffer.options.amplified_key": "buffer.transform.out_key (and agent.loss.reward_key / target_reward_key)",
    "buffer.options.amplify": "buffer.transform=null (false) ",
    "buffer.options.rebalance": "buffer/sampler=window (false)",
    "buffer.options.": "buffer.sampler.",
    "buffer.amplify_targets": "agent.loss.reward_key / agent.loss.target_reward_key (the keys the loss reads)",
    "buffer.kind": "nothing (the agent checks the sampler it is given)",
    "value.name": "nothing (value=<file> names the estimator class)",
    "intrinsic.name": "nothing (intrinsic=<file> names the class)",
    "agent.name": "nothing (agent=<file> names the class)",
}


def check_spelling(overrides: list[str]) -> None:
    """Refuse an override of a key that was renamed, giving its new spelling.

    Raises:
        SystemExit: with the old and the new spelling."""
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        for old, new in RENAMED.items():
            if key == old or (old.endswith(".") and key.startswith(old)):
                hint = new + key[len(old):] if old.endswith(".") else new
                raise SystemExit(f"error: {key} was renamed: use {hint} (docs/TRAINING.md, Config layout)")


def load_plugins(argv: list[str] | None = None) -> list[str]:
    """The registration hook, run before Hydra composes: import the modules of ``plugins=[a,b]`` (or
    ``plugins=a``) on the command line, so they can :func:`register` their schemas; refuse renamed keys and absurdly nested values."""
    from analysis.stored import check_arguments

    args = sys.argv[1:] if argv is None else list(argv)
    check_arguments(args)   # before Hydra parses them
    check_spelling([a for a in args if "=" in a and not a.startswith("-")])
    names = []
    for a in args:
        if a.lstrip("+").startswith("plugins="):
            value = a.split("=", 1)[1].strip("[]")
            names += [n.strip() for n in value.split(",") if n.strip()]
    for n in names:
        importlib.import_module(n)
    return names
