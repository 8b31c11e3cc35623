"""What a config may build: the ``_target_`` allow-list, and bounded reading of stored configs.

A run directory may come from someone else, and its stored configs (``.hydra/config.yaml``, the checkpoint's
``config``) are data: a ``_target_`` in them must never import or call anything this project does not build
itself. :func:`allowed_targets` collects, per top-level config group (``agent``, ``value``, ``env``, ``backend``,
...), every ``_target_`` that the project's own config tree declares: the ``conf/**/*.yaml`` files and the schemas
in Hydra's ConfigStore (a component registered with :func:`training.configs.register_configs` is declared the same
way). :func:`check_targets` refuses a node holding any other ``_target_`` (or one under another group), naming the
key; it runs before every ``hydra.utils.instantiate`` / ``get_class`` of a config node, so a command-line
``value._target_=os.system`` is refused as well.

Stored YAML is read with :func:`analysis.stored.load_yaml` (safe loader, size bounded with aliases expanded).
"""
from __future__ import annotations

import functools
import pathlib

import yaml

from analysis.stored import MAX_NODES, load_yaml, walk  # noqa: F401  (the bounded reading of stored configs)

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"
class TargetError(ValueError):
    """A config node names a ``_target_`` that the project's config tree does not declare."""


def _declared_in(data, prefix: str, out: dict[str, set]) -> None:
    for path, node in walk(data):
        if isinstance(node, dict) and isinstance(node.get("_target_"), str):
            full = f"{prefix}.{path}" if prefix and path else prefix or path
            out.setdefault(full.split(".")[0].split("[")[0], set()).add(node["_target_"])


@functools.lru_cache(maxsize=1)
def _from_files() -> dict[str, frozenset]:
    out: dict[str, set] = {}
    for f in sorted(CONF.rglob("*.yaml")):
        rel = f.relative_to(CONF)
        if rel.parts[0] == "hydra":
            continue
        text = f.read_text()
        package = ".".join(rel.parts[:-1])  # Hydra's default package: the group's path
        for line in text.splitlines()[:3]:
            if line.startswith("# @package"):
                package = line.split("@package", 1)[1].strip()
                package = "" if package == "_global_" else package
        _declared_in(yaml.safe_load(text), package, out)
    return {k: frozenset(v) for k, v in out.items()}


def _from_config_store() -> dict[str, set]:
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    out: dict[str, set] = {}

    def visit(tree: dict, group: str):
        for name, item in tree.items():
            if isinstance(item, dict):
                visit(item, f"{group}/{name}" if group else name)
            elif group and not group.startswith("hydra") and getattr(item, "node", None) is not None:
                node = OmegaConf.to_container(item.node, resolve=False)
                package = item.package if item.package not in (None, "_group_") else group.replace("/", ".")
                _declared_in(node, "" if package == "_global_" else package, out)
    visit(ConfigStore.instance().repo, "")
    return out


def allowed_targets() -> dict[str, frozenset]:
    """{top-level group: the ``_target_`` values the project's config tree declares under it}."""
    out = {k: set(v) for k, v in _from_files().items()}
    for k, v in _from_config_store().items():
        out.setdefault(k, set()).update(v)
    return {k: frozenset(v) for k, v in out.items()}


def check_targets(node, where: str = "", source: str = "config") -> None:
    """Refuse ``node`` if any ``_target_`` in it is not one the project declares (:func:`allowed_targets`).

    A plain-container node is a resolved config: an interpolation (``${...}``) left in it is refused too (it would
    be evaluated when the node is instantiated, e.g. ``${oc.env:OPENAI_API_KEY}``).

    Args:
        node: a config (plain containers or a DictConfig).
        where: the node's key path in its app's config (``""``: the whole config; ``"value"``: the value node),
            so each ``_target_`` is checked against its own group; a node of unknown place (``where=""`` and a
            bare component node) is checked against every group's targets.
        source: what the node was read from, for the message (a file, "the command line", ...).
    """
    plain = isinstance(node, dict)
    if not plain:
        from omegaconf import DictConfig, OmegaConf

        if not isinstance(node, DictConfig):
            return
        node = OmegaConf.to_container(node, resolve=False)
    allowed = allowed_targets()
    everything = frozenset().union(*allowed.values())
    for path, sub in walk(node, where=source):
        key = ".".join(p for p in (where, path) if p)
        if plain and isinstance(sub, str) and "${" in sub:  # a resolved config: nothing is left to evaluate
            raise TargetError(f"{source}: {key}={sub!r} is an interpolation; a stored or resolved config holds "
                              "values only, and interpolations in it are never evaluated")
        if not (isinstance(sub, dict) and "_target_" in sub):
            continue
        target, group = sub["_target_"], key.split(".")[0].split("[")[0]
        ok = allowed.get(group, everything) if where or group in allowed else everything
        if not isinstance(target, str) or target not in ok:
            choices = ", ".join(sorted(ok)) or "none"
            raise TargetError(f"{source}: {key + '.' if key else ''}_target_={target!r} is not a class this project's "
                              f"config tree declares{' for ' + group if group in allowed else ''} (allowed: "
                              f"{choices}); a stored or given config never names code to run")


def check_new_keys(overrides, cfg) -> None:
    """Refuse ``+group.key=...`` / ``++group.key=...`` overrides that add a key its schema does not have to a typed
    node (a node composed from a schema dataclass, ``cfg`` being the composed DictConfig): a misspelt or smuggled
    option fails here, naming it, instead of reaching the component. ``++`` on an existing option is allowed."""
    import dataclasses

    from omegaconf import DictConfig, OmegaConf

    for o in overrides:
        if not o.startswith("+") or "=" not in o:
            continue
        key = o.split("=", 1)[0].lstrip("+")
        parts, node = key.split("."), cfg
        for i, part in enumerate(parts):
            if not isinstance(node, DictConfig):
                break
            schema = OmegaConf.get_type(node)
            if dataclasses.is_dataclass(schema) and part not in {f.name for f in dataclasses.fields(schema)}:
                where = ".".join(parts[:i]) or "the config"
                raise TargetError(f"{o.split('=', 1)[0]}: {where} is typed by {schema.__name__}, which has no option "
                                  f"{part!r}; set one of its options (see conf/<group>/*.yaml) instead of adding a key")
            node = node._get_node(part) if part in node else None
