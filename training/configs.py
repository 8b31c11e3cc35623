"""Config schemas, derived from the ``_target_`` of every config node by one scan of ``conf/``, and the start-up
plugin hook.

A component's signature is its schema: :func:`schema_of` turns a class's (or function's) keyword parameters —
their types and defaults — into a dataclass, so an option and its default are written once, in the class.
:func:`register_tree` scans a config folder (``conf/``, and a plugin's ``hydra.searchpath`` folder): the node of
every ``<group>/<option>.yaml`` (or the one it extends in its defaults list) names its class, whose schema is
stored as ``schema/<group>/<option>``; ``conf/train.yaml`` merges the schema of each group's choice under the
file (``- optional schema/buffer/sampler@buffer.sampler: ${choice:buffer/sampler}``). So a key the class does not
take, a value of the wrong type or a choice outside a ``Literal`` fails when Hydra composes
(``buffer.sampler.fractoin=0.5``, ``buffer.sampler.mode=poool``, ``num_envs=2.5``), whatever group or depth the
node sits at, and the YAML files set only what differs from the signature's defaults. The parameters the run
binds (the world model, γ, the env's sizes) are not options: :data:`BOUND`.

Nested nodes are built as they are written: a buffer node names its ``storage``, and pulls in its ``sampler`` and
``transform`` from their groups (torchrl's ``ReplayBuffer(storage=, sampler=, transform=)``), a value node names
its estimator class with ``_partial_: true`` (the agent binds the world model and γ), and
:func:`training.setup.build` instantiates them in one place.

A class swapped on the command line, ``buffer.sampler._target_=replay.WindowSampler``, types its node the same way
(:func:`register_swaps` before composing, :func:`apply_swaps` after): the options the files set for the group's own
class that the new class does not take are dropped and named, one given on the command line is an error.

Plugins (``docs/EXTENDING.md``): ``plugins=[mypkg]`` on the command line imports ``mypkg`` before Hydra composes
(:func:`load_plugins`, called by the entry points), and its YAML files, from ``hydra.searchpath=[file://<folder>]``,
are scanned like ``conf/``: a plugin is its module and its YAML files, nothing registered by hand.
"""
from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import pathlib
import sys
import types
import typing
from typing import Any, List, Optional

import yaml
from hydra.core.config_store import ConfigStore
from hydra.utils import get_object
from omegaconf import MISSING, OmegaConf

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"
_PRIMITIVE = (int, float, bool, str)
_CHOICES: dict[tuple, type] = {}
#: the first module names of the project's packages (a subclass's ``**options`` are followed into their classes)
_PROJECT = ("cellworld", "modules", "losses", "replay", "training", "llm_agent")

#: the parameters of a node's class that the run binds, by where the node sits: not options of the config
BOUND = {"env": ("num_envs", "device", "config", "dtype", "compile_engine"),
         "model": ("obs_dim", "action_dim"),
         "agent": ("env", "run"),
         "agent.loss": ("world_model", "discount", "surprise_coef", "surprise_target", "seed"),
         "agent.planner": ("world_model", "discount", "horizon", "seed", "precision"),
         "value": ("world_model", "gamma", "generator", "value_network"),
         "buffer": ("seed", "priority_key"),
         "data": ("observation", "world", "device"),
         "logger": ("run_dir", "config", "resume_step"),
         "intrinsic": (),
         # the LLM app (llm_agent.run): the device it runs on; the API key is read from the environment variable
         # the node's api_key_env names, never a config value
         "backend": ("device", "api_key")}


def _choices(values: tuple) -> type:
    """A ``Literal`` of strings as an Enum OmegaConf checks (one Enum per set of choices)."""
    if values not in _CHOICES:
        _CHOICES[values] = enum.Enum("Choice_" + "_".join(values), {v: v for v in values}, type=str)
    return _CHOICES[values]


def field_type(hint) -> Any:
    """The OmegaConf type of an annotation: primitives, ``Optional``, ``List``, ``Literal`` of strings (an Enum), a
    dataclass, else ``Any`` (checked by the class itself)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in _PRIMITIVE or (isinstance(hint, type) and dataclasses.is_dataclass(hint)):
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


def _parameters(component) -> list[tuple[str, inspect.Parameter, dict, Any]]:
    """(name, parameter, type hints, owner) of ``component``'s signature (no ``self``). A class whose ``__init__``
    takes ``**options`` has, after its own, the fields of the dataclass its ``config`` parameter is annotated with
    (the env: ``BotEvadeEnv(**options)`` → :class:`cellworld.config.BotEvadeConfig`), else the parameters of its
    base class when that is one of this project's (a plugin's loss or planner passing its options on)."""
    fn = component.__init__ if inspect.isclass(component) else component
    hints = typing.get_type_hints(fn)
    params = list(inspect.signature(fn).parameters.items())[1 if inspect.isclass(component) else 0:]
    out = [(n, p, hints, component) for n, p in params]
    if not (inspect.isclass(component) and any(p.kind == p.VAR_KEYWORD for _, p in params)):
        return out
    own = {n for n, _ in params}
    config = [a for a in typing.get_args(hints.get("config")) + (hints.get("config"),)
              if isinstance(a, type) and dataclasses.is_dataclass(a)]
    if config:
        more = _parameters(config[0])
    else:
        base = next(c for c in component.__mro__[1:] if "__init__" in vars(c))
        more = _parameters(base) if base.__module__.split(".")[0] in _PROJECT else []
    return out + [row for row in more if row[0] not in own]


def schema_of(component, target: str | None = None, *, exclude=(), partial: bool = False,
              nested: dict | None = None) -> type:
    """A schema dataclass of ``component``'s keyword parameters (annotations → types, defaults → defaults,
    none → ``???``), with ``_target_`` (default: the component's import path) and ``_partial_`` when
    ``partial`` (the run binds ``exclude``, e.g. the world model and γ). ``nested``: the schemas of parameters
    whose values are config nodes themselves (a buffer's ``storage``)."""
    nested = nested or {}
    target = target or f"{component.__module__}.{component.__qualname__}"
    fields = [("_target_", str, target)] + ([("_partial_", bool, True)] if partial else [])
    for name, p, hints, owner in _parameters(component):
        if name in exclude or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if name in nested:
            fields.append((name, nested[name], dataclasses.field(default_factory=nested[name])))
            continue
        kind = field_type(hints.get(name, Any))
        default = MISSING if p.default is p.empty else p.default
        if repr(default) == "<factory>":                    # a dataclass field's default_factory
            default = {f.name: f for f in dataclasses.fields(owner)}[name].default_factory()
        if isinstance(default, (list, dict, tuple)):
            default = dataclasses.field(default_factory=lambda d=default: list(d) if isinstance(d, tuple) else d.copy())
        elif isinstance(default, str) and isinstance(kind, type) and issubclass(kind, enum.Enum):
            default = kind(default)
        fields.append((name, kind, default))
    schema = dataclasses.make_dataclass(f"{getattr(component, '__name__', 'Node')}Schema", fields)
    schema.__module__ = __name__
    return schema


def node_schema(node: dict, where: str) -> type:
    """The schema of a config node that names its class (``_target_``), sitting at ``where`` (``buffer``,
    ``agent.loss``): the class's signature less what the run binds there (:data:`BOUND`), ``_partial_`` if the
    node has it, and the schemas of the nested nodes that name a class of their own (a buffer's ``storage``)."""
    nested = {k: node_schema(v, f"{where}.{k}") for k, v in node.items()
              if isinstance(v, dict) and isinstance(v.get("_target_"), str)}
    return schema_of(get_object(node["_target_"]), node["_target_"], exclude=BOUND.get(where, ()),
                     partial=node.get("_partial_") is True, nested=nested)


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def scan(root, groups=None) -> dict[tuple[str, str], tuple[str, dict]]:
    """``(group, option)`` → (where its node sits, the node as its file and the files it extends write it) of
    every ``<group>/<option>.yaml`` under ``root`` (in the top-level ``groups``; None: all) whose node names a
    class; a file extends another of its group through a plain entry of its defaults list (``- botevade``)."""
    root = pathlib.Path(root)
    raw: dict[tuple[str, str], tuple[str, dict, list]] = {}
    for f in sorted(root.rglob("*.yaml")):
        rel = f.relative_to(root)
        if len(rel.parts) < 2 or rel.parts[0] == "hydra" or (groups is not None and rel.parts[0] not in groups):
            continue
        group, text = "/".join(rel.parts[:-1]), f.read_text()
        where = group.replace("/", ".")
        for line in text.splitlines()[:3]:
            if line.startswith("# @package"):
                where = line.split("@package", 1)[1].strip()
        data = yaml.safe_load(text) or {}
        if not isinstance(data, dict):
            continue
        if where == "_global_":                             # an agent file setting training keys too: its node
            where, sub = group.replace("/", "."), data
            for part in where.split("."):
                sub = sub.get(part) if isinstance(sub, dict) else None
            data = {**(sub if isinstance(sub, dict) else {}), "defaults": data.get("defaults")}
        raw[(group, rel.stem)] = (where, {k: v for k, v in data.items() if k != "defaults"},
                                  [d for d in data.get("defaults") or [] if isinstance(d, str)])

    def node(key, seen=()) -> dict:
        where, own, parents = raw[key]
        out: dict = {}
        for parent in parents:
            if parent != "_self_" and (key[0], parent) in raw and (key[0], parent) not in seen:
                out = _merge(out, node((key[0], parent), seen + (key,)))
        return _merge(out, own)

    out = {}
    for key, (where, _, _) in raw.items():
        n = node(key)
        if isinstance(n.get("_target_"), str):
            out[key] = (where, n)
    return out


#: the top-level config groups of the training app (``conf/train.yaml``)
TRAIN_GROUPS = ("env", "agent", "model", "buffer", "value", "intrinsic", "logger", "data")


def register_tree(root, groups=None) -> list[str]:
    """Store the schema of every option under ``root`` (in ``groups``) that names a class (:func:`scan`,
    :func:`node_schema`) as ``schema/<group>/<option>`` in Hydra's ConfigStore, at its node's place; returns the
    ``<group>/<option>`` names.

    Raises:
        ValueError: an option's ``_target_`` cannot be imported, naming its file."""
    cs = ConfigStore.instance()
    names = []
    for (group, option), (where, n) in scan(root, groups).items():
        try:
            schema = node_schema(n, where)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"{root}/{group}/{option}.yaml: its _target_ {n['_target_']!r} cannot be imported "
                             f"({type(e).__name__}: {e}); a plugin's module goes in plugins=[...]") from None
        cs.store(group=f"schema/{group}", name=option, node=schema, package=where)
        names.append(f"{group}/{option}")
    return names


def _choice(group: str, *, _root_) -> str:
    """``${choice:<group>}`` in a defaults list: the option chosen for ``group`` (``"None"`` when none is)."""
    return str(OmegaConf.select(_root_, group, default=None))


if not OmegaConf.has_resolver("choice"):
    OmegaConf.register_new_resolver("choice", _choice)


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
    members: int = 1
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


def register_configs() -> None:
    """The schemas of the training app's options in ``conf/`` (:func:`register_tree`) and the top-level
    ``base_train``."""
    register_tree(CONF, TRAIN_GROUPS)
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


#: this process's command-line class swaps (``buffer.sampler._target_=replay.WindowSampler``): node path → (the
#: new class's schema, the keys of the files' classes it does not take, dropped after composing)
SWAPS: dict[str, tuple[type, tuple[str, ...]]] = {}


def _stored_schemas(group: str) -> dict[str, type]:
    """option → the schema stored as ``schema/<group>/<option>`` (:func:`register_tree`)."""
    cs = ConfigStore.instance()
    try:
        names = cs.list(f"schema/{group}")
    except OSError:                                     # no such group
        return {}
    out = {}
    for name in names:
        if name.endswith(".yaml"):
            schema = OmegaConf.get_type(cs.load(f"schema/{group}/{name}").node)
            if dataclasses.is_dataclass(schema):
                out[name[:-len(".yaml")]] = schema
    return out


def register_swaps(overrides: list[str]) -> dict[str, tuple[type, tuple[str, ...]]]:
    """Type the nodes whose class the command line swaps (``<node>._target_=<class>``, ``<node>`` a config group's
    node at any depth: ``buffer.sampler``) by the new class's signature, whichever option of the group is chosen:
    the group's stored schemas are replaced by the new class's, plus the options of the files' classes that the
    new one does not take (typed ``Any``, unset), so those files still compose; :func:`apply_swaps` drops them
    after composing. A key of the node set on the command line that the new class does not take is an error.

    Raises:
        SystemExit: a ``_target_`` this project does not declare, a sweep over ``_target_`` values, or a
            command-line option the new class does not take."""
    from .targets import TargetError, check_targets

    for o in overrides:
        key, value = o.split("=", 1)
        if o.startswith("~") or not key.lstrip("+").endswith("._target_"):
            continue
        node = key.lstrip("+").removesuffix("._target_")
        group = node.replace(".", "/")
        stored = _stored_schemas(group)
        if not stored:
            continue                                    # not a group's node: the launch's checks judge it
        if any(c in value for c in ",[]()*"):
            raise SystemExit(f"error: {o}: a sweep over a node's class is not one run's config; sweep over the "
                             f"group's files instead, {group}=<option>,<option> (docs/EXTENDING.md)")
        try:
            check_targets({"_target_": value}, where=node, source="the command line")
        except TargetError as e:
            raise SystemExit(f"error: {e}") from None
        partial = any("_partial_" in {f.name for f in dataclasses.fields(s)} for s in stored.values())
        new = node_schema({"_target_": value, **({"_partial_": True} if partial else {})}, node)
        own = {f.name for f in dataclasses.fields(new)}
        for other in overrides:
            okey = other.split("=", 1)[0].lstrip("+~")
            if okey.startswith(node + ".") and okey[len(node) + 1:].split(".")[0] not in own:
                raise SystemExit(f"error: {other.split('=', 1)[0]}: {value} ({key} on the command line) takes no "
                                 f"option {okey[len(node) + 1:].split('.')[0]!r}; its options: "
                                 f"{', '.join(sorted(own - {'_target_', '_partial_'}))}")
        extra = tuple(sorted({f.name for s in stored.values() for f in dataclasses.fields(s)} - own))
        union = dataclasses.make_dataclass(new.__name__, [(k, Any, dataclasses.field(default=MISSING))
                                                          for k in extra], bases=(new,))
        union.__module__ = __name__
        for option in stored:
            ConfigStore.instance().store(group=f"schema/{group}", name=option, node=union, package=node)
        SWAPS[node] = (new, extra)
    return SWAPS


def apply_swaps(cfg, say=print) -> None:
    """Give each swapped node of the composed ``cfg`` (:func:`register_swaps`) the new class's schema: the options
    of the files' class that the new class does not take are dropped, and those a file set are named, once."""
    for node, (schema, extra) in SWAPS.items():
        parent_path, _, name = node.rpartition(".")
        parent = OmegaConf.select(cfg, parent_path) if parent_path else cfg
        if parent is None or OmegaConf.select(cfg, node) is None:
            continue
        sub = parent._get_node(name)
        dropped = [k for k in extra if k in sub and not OmegaConf.is_missing(sub, k)]
        kept = {k: v for k, v in OmegaConf.to_container(sub, resolve=False).items() if k not in extra}
        parent[name] = OmegaConf.merge(OmegaConf.structured(schema), kept)
        if dropped:
            say(f"{node}._target_={kept['_target_']}: dropped {', '.join(f'{node}.{k}' for k in dropped)} (set by the "
                "config files for the group's own class; the new class takes no such option)")


def load_plugins(argv: list[str] | None = None) -> list[str]:
    """The registration hook, run before Hydra composes: import the modules of ``plugins=[a,b]`` (or
    ``plugins=a``) on the command line, and register the schemas of the options in the ``hydra.searchpath=[file://...]``
    folders (:func:`register_tree`), then type the nodes whose class the command line swaps (:func:`register_swaps`);
    refuse renamed keys and absurdly nested values."""
    from analysis.stored import check_arguments

    args = sys.argv[1:] if argv is None else list(argv)
    check_arguments(args)   # before Hydra parses them
    overrides = [a for a in args if "=" in a and not a.startswith("-")]
    check_spelling(overrides)
    names = []
    for a in args:
        if a.lstrip("+").startswith("plugins="):
            value = a.split("=", 1)[1].strip("[]")
            names += [n.strip() for n in value.split(",") if n.strip()]
    for n in names:
        importlib.import_module(n)
    for a in args:                  # the plugins' YAML files: their schemas, like conf/'s
        if a.lstrip("+").startswith("hydra.searchpath="):
            for entry in a.split("=", 1)[1].strip("[]").split(","):
                if entry.strip().startswith("file://"):
                    register_tree(entry.strip()[len("file://"):], TRAIN_GROUPS)
    register_swaps(overrides)       # after the plugins' schemas: a plugin's class may be swapped in, or out
    return names
