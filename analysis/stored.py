"""What runs store, read as data, and how their output directories are named (used by every app).

:func:`load_yaml` reads a stored YAML file (``.hydra/config.yaml``, ``overrides.yaml``) with the safe loader and
a bound on its size *with aliases expanded* (:data:`MAX_NODES`): a few hundred bytes of nested anchors cannot make
a later walk take minutes. :func:`launch_id` is the ``${launch_id:}`` resolver of the apps' output directories
(``${now:...}-${launch_id:}``), registered on import.
"""
from __future__ import annotations

import os
import pathlib
import secrets

import yaml
from omegaconf import OmegaConf

#: containers + leaves of a stored config with aliases expanded (a training config has ~300)
MAX_NODES = 100_000
#: config keys that may differ between the launches of one run (how it runs, not what it trains): a resume may
#: change them, and studies ignore them when they match runs to conditions
RUNTIME_KEYS = ("resume", "progress", "num_threads", "members")


def walk(obj, limit: int = MAX_NODES, where: str = "config"):
    """Yield ``(key path, value)`` for every node of ``obj`` (dicts and lists), aliases expanded, iteratively
    (no recursion limit); raise :class:`ValueError` after ``limit`` nodes (an alias bomb or absurd input)."""
    stack, n = [("", obj)], 0
    while stack:
        path, node = stack.pop()
        n += 1
        if n > limit:
            raise ValueError(f"{where}: more than {limit} nodes once YAML aliases are expanded; a stored config is a "
                             "few hundred (refusing a file built to make every walk over it explode)")
        yield path, node
        if isinstance(node, dict):
            stack += [(f"{path}.{k}" if path else str(k), v) for k, v in reversed(list(node.items()))]
        elif isinstance(node, (list, tuple)):
            stack += [(f"{path}[{i}]", v) for i, v in reversed(list(enumerate(node)))]


#: brackets an override or a stored value may nest (a training config nests 4 deep)
MAX_DEPTH = 64


def nesting(text: str) -> int:
    """The deepest bracket nesting (``[``, ``{``, ``(``) of ``text``, counted in one pass (no parser recursion)."""
    depth = deepest = 0
    for c in text:
        if c in "[{(":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]})":
            depth -= 1
    return deepest


def check_arguments(argv, limit: int = MAX_DEPTH) -> None:
    """Refuse (``SystemExit``, one line) a command-line argument nested deeper than ``limit`` brackets before
    Hydra parses it (its parser recurses: 5,000 levels are a RecursionError traceback)."""
    for a in argv:
        if nesting(a) > limit:
            key = a.split("=", 1)[0][:60]
            raise SystemExit(f"error: {key}: a value nested {nesting(a)} brackets deep; at most {limit} are taken")


def load_yaml(path, limit: int = MAX_NODES):
    """A stored YAML file (safe loader: plain data only) whose alias-expanded size is at most ``limit`` nodes."""
    path = pathlib.Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not a valid YAML file ({type(e).__name__}: {str(e)[:200]})") from None
    except RecursionError:  # the safe loader's composer recurses once per nesting level
        raise ValueError(f"{path}: nested too deeply to be a stored config (a training config nests 4 deep)") from None
    for _ in walk(data, limit, str(path)):
        pass
    return data



def load_overrides(path) -> list[str]:
    """A stored ``overrides.yaml`` (bounded, as :func:`load_yaml`): a list of plain strings, never resolved."""
    items = load_yaml(path) or []
    if not (isinstance(items, list) and all(isinstance(x, str) for x in items)):
        raise ValueError(f"{path}: stored overrides must be a list of strings")
    return items

_LAUNCH_IDS: dict[int, str] = {}  # pid -> its launch id (a forked child gets its own)


def launch_id() -> str:
    """This launch's part of an output directory name: the pid and 4 random hex digits (``12345-a3f9``), the same
    for every use within one process. The apps that write a new directory per launch (evaluate, policy_kl,
    analyze, llm_agent) name it ``${now:...}-${launch_id:}``, so two launches in the same second never share one."""
    return _LAUNCH_IDS.setdefault(os.getpid(), f"{os.getpid()}-{secrets.token_hex(2)}")


if not OmegaConf.has_resolver("launch_id"):
    OmegaConf.register_new_resolver("launch_id", launch_id)
