"""Run directories: one run, one directory, one config that nothing rewrites.

A run directory is the identity of a run. :func:`open_run` is called once at start-up:

* **new directory** — the resolved config and the command-line overrides are written once, to
  ``.hydra/config.yaml`` and ``.hydra/overrides.yaml`` (Hydra's own writer is off: ``hydra.output_subdir: null``);
* **existing run** — the stored config is the one that runs. A launch with the run's own overrides (a re-launched
  sweep) or a subset of them (``hydra.run.dir=<dir>`` alone) resumes it; other overrides are applied on top of the
  stored ones and recomposed, and if that changes any key (other than :data:`RUNTIME_KEYS`) the launch is refused
  with the differing keys (``seed=1`` on a seed-0 run is an error).
  ``resume=false`` refuses any existing run (start fresh in a new directory). A run stored before the configs had
  ``_target_`` keys gets them from its overrides recomposed (:func:`with_targets`); its values stay the stored ones.

The stored files are data: they are read with a bound on their alias-expanded size, and the config that runs
names no ``_target_`` the project's config tree does not declare (:mod:`training.targets`).

:class:`RunLock` keeps two processes from training in one directory (a sweep whose jobs share a folder fails
loudly instead of corrupting both runs). :func:`launch_id` names the per-launch output directories of the apps.
"""
from __future__ import annotations

import fcntl
import os
import pathlib
import re
from collections.abc import Callable

import yaml

from analysis.stored import MAX_DEPTH, RUNTIME_KEYS, launch_id, load_overrides, nesting  # noqa: F401  (launch_id: registers ${launch_id:})

from .targets import TargetError, check_targets, load_yaml

CONFIG = pathlib.Path(".hydra") / "config.yaml"
OVERRIDES = pathlib.Path(".hydra") / "overrides.yaml"
LOCK = "run.lock"


class RunDirError(RuntimeError):
    """A launch that would mix two runs in one directory."""




def override_key(override: str) -> str:
    """``"agent.lr=1e-3"`` → ``"agent.lr"`` (``+``/``++``/``~`` prefixes dropped)."""
    return override.split("=", 1)[0].lstrip("+~")


def flatten(cfg, prefix: str = "") -> dict:
    """Nested dicts → {"a.b.c": leaf}."""
    if not isinstance(cfg, dict):
        return {prefix: cfg}
    out = {}
    for k, v in cfg.items():
        out.update(flatten(v, f"{prefix}{k}."))
    return out if out or not prefix else {prefix[:-1]: {}}


def config_diff(old: dict, new: dict, ignore=RUNTIME_KEYS) -> dict[str, tuple]:
    """{key: (old value, new value)} for every leaf that differs (missing leaves read as ``<absent>``)."""
    a, b = flatten(old), flatten(new)
    missing = "<absent>"
    keys = sorted(set(a) | set(b))
    return {k.rstrip("."): (a.get(k, missing), b.get(k, missing)) for k in keys
            if a.get(k, missing) != b.get(k, missing) and k.split(".")[0] not in ignore}


def _load(path):
    try:
        return load_yaml(path)
    except (OSError, ValueError) as e:
        raise RunDirError(str(e)) from None


def stored_config(run_dir) -> dict | None:
    """The run's ``.hydra/config.yaml`` (bounded: :func:`training.targets.load_yaml`), None if there is none."""
    path = pathlib.Path(run_dir) / CONFIG
    if not path.exists():
        return None
    cfg = _load(path)
    if not isinstance(cfg, dict):
        raise RunDirError(f"{path}: a stored config must be a mapping, got {type(cfg).__name__}")
    return cfg


#: a stored override: ``key=value`` or ``+key=value`` / ``++key=value``, the key a dotted path of identifiers
_OVERRIDE = re.compile(r"(\+{0,2})([A-Za-z_]\w*(?:\.[A-Za-z_][\w-]*)*)=(.*)", re.S)


def check_overrides(overrides, source) -> list[str]:
    """Refuse (:class:`RunDirError`, naming ``source`` and the override) stored overrides that are anything but
    ``key=value`` of a key of the training config: no ``hydra.*`` key (``hydra.searchpath=[pkg://<module>]``
    would import a module when composed), no interpolation (``${oc.env:X}``: never evaluated, nor printed
    resolved), no sweep or other grammar a single run's overrides never hold. Checked before anything composes."""
    import dataclasses

    from hydra.core.override_parser.overrides_parser import OverridesParser

    from .configs import TrainSchema

    known = {f.name for f in dataclasses.fields(TrainSchema)} - {"defaults"}
    parser = OverridesParser.create()
    for o in overrides:
        m = _OVERRIDE.fullmatch(o)
        why = None
        if m is None:
            why = "not a plain key=value override"
        elif m.group(2).split(".")[0] not in known:
            why = (f"{m.group(2).split('.')[0]!r} is not a key of the training config (a run stores only its own "
                   "overrides; hydra.* and other keys are never composed from a run directory)")
        elif "$" in m.group(3):
            why = "an interpolation (never evaluated from a run directory)"
        elif nesting(m.group(3)) > MAX_DEPTH:
            why = f"nested {nesting(m.group(3))} brackets deep (at most {MAX_DEPTH})"
        else:
            try:
                parsed = parser.parse_override(o)
                why = "a sweep (a run's stored overrides are single values)" if parsed.is_sweep_override() else None
            except Exception as e:  # noqa: BLE001: Hydra's grammar errors, RecursionError of absurd nesting
                why = f"not a valid override ({type(e).__name__})"
        if why:
            text = o if len(o) <= 80 else o[:77] + "..."
            raise RunDirError(f"{source}: refusing the stored override {text!r}: {why}. Stored overrides are "
                              "plain key=value lines of training config keys; fix or delete the file (the run's "
                              ".hydra/config.yaml is what resumes), or start a new run")
    return list(overrides)


def stored_overrides(run_dir) -> list[str]:
    """The run's ``.hydra/overrides.yaml`` (a list of strings; missing: none), checked by :func:`check_overrides`
    before anything composes them."""
    path = pathlib.Path(run_dir) / OVERRIDES
    if not path.exists():
        return []
    try:
        return check_overrides(load_overrides(path), path)
    except (OSError, ValueError) as e:
        raise RunDirError(str(e)) from None


def open_run(run_dir, cfg: dict, overrides: list[str], compose: Callable[[list[str]], dict]) -> dict:
    """The config this launch must run with (see the module docstring); writes the record of a new run.

    Args:
        run_dir: the run directory.
        cfg: this launch's resolved config.
        overrides: this launch's command-line (task) overrides.
        compose: overrides → resolved config (Hydra's compose API over the app's config).
    """
    run_dir = pathlib.Path(run_dir)
    stored = stored_config(run_dir)
    if stored is None:
        check_targets(cfg, source="this launch's config")
        (run_dir / CONFIG).parent.mkdir(parents=True, exist_ok=True)
        with open(run_dir / CONFIG, "x") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        with open(run_dir / OVERRIDES, "x") as f:
            yaml.safe_dump(list(overrides), f)
        return cfg
    if cfg.get("resume", True) is False:
        raise RunDirError(f"{run_dir} already holds a run and resume=false never reuses a run directory: "
                          "choose a new hydra.run.dir (or hydra.sweep.dir)")
    old = stored_overrides(run_dir)
    mine = [o for o in overrides if override_key(o) not in RUNTIME_KEYS]
    # the run's own overrides (or a subset: hydra.run.dir alone) identify it, even if defaults changed since
    diff = {} if set(mine) <= set(map(str, old)) else config_diff(stored, compose(list(old) + mine))
    if diff:
        lines = "\n".join(f"  {k}: {a!r} (stored) -> {b!r} (this launch)" for k, a, b in
                          ((k, *v) for k, v in list(diff.items())[:20]))
        more = f"\n  ... and {len(diff) - 20} more" if len(diff) > 20 else ""
        raise RunDirError(f"{run_dir} holds a run with a different config; refusing to mix two runs in one "
                          f"directory. Differing keys:\n{lines}{more}\nResume with `hydra.run.dir={run_dir}` and "
                          "no other overrides, or start a new run in a new directory.")
    out = dict(stored) if compose is None else with_targets(dict(stored), lambda: compose(list(old)))
    out.update({k: cfg[k] for k in RUNTIME_KEYS if k in cfg})
    try:
        check_targets(out, source=str(run_dir / CONFIG))
    except TargetError as e:
        raise RunDirError(str(e)) from None
    return out


def discard_fresh_dir(run_dir) -> None:
    """Remove ``run_dir`` if this launch created it and wrote nothing of a run (only Hydra's ``*.log``), then its
    parents that are left empty (up to the working directory): a refused launch leaves no directory behind."""
    run_dir = pathlib.Path(run_dir).resolve()
    if not run_dir.is_dir() or (run_dir / CONFIG).exists():
        return
    entries = list(run_dir.iterdir())
    if not all(e.is_file() and e.suffix == ".log" for e in entries):
        return
    for e in entries:
        e.unlink()
    run_dir.rmdir()
    cwd = pathlib.Path.cwd().resolve()
    for d in run_dir.parents:
        if cwd not in d.parents:                        # only the folders Hydra made below the working directory
            break
        try:
            d.rmdir()
        except OSError:                                 # not empty: someone else's
            break


BUILD_KEYS = ("_target_", "_partial_")


def with_targets(cfg: dict, recompose: Callable[[], dict]) -> dict:
    """``cfg`` with the ``_target_`` / ``_partial_`` keys of ``recompose()`` added where it lacks them (configs
    stored before the components were built by ``hydra.utils.instantiate``); ``cfg`` itself when it has them."""
    if "_target_" in (cfg.get("agent") or {}):
        return cfg

    def graft(old, new):
        if not (isinstance(old, dict) and isinstance(new, dict)):
            return old
        out = {k: graft(v, new.get(k)) for k, v in old.items()}
        out.update({k: new[k] for k in BUILD_KEYS if k in new and k not in old})
        return out
    return graft(cfg, recompose())


class RunLock:
    """``run.lock``: an exclusive ``flock`` on the file, which then holds the owner's pid (for the message).

    The kernel drops the lock when its process ends, however it ends, so there is no stale lock to judge and
    take over; a lock file that exists but is not locked (a crashed owner, an empty file) is simply taken. After
    locking, the file is checked to still be the one at ``run.lock`` (an owner that released it may have
    unlinked it meanwhile); otherwise the lock is taken again."""

    def __init__(self, run_dir):
        self.path = pathlib.Path(run_dir) / LOCK
        self.fd: int | None = None

    @property
    def held(self) -> bool:
        return self.fd is not None

    def __enter__(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                pid = _read_pid(self.path)
                raise RunDirError(f"another process{f' (pid {pid})' if pid else ''} is training in "
                                  f"{self.path.parent}; two runs never share a directory") from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)                                 # unlinked by its last owner: lock the new file
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            self.path.unlink(missing_ok=True)            # while still locked: a waiter re-checks the inode
            os.close(self.fd)
            self.fd = None


def _read_pid(path) -> int | None:
    try:
        return int(pathlib.Path(path).read_text().strip())
    except (OSError, ValueError):
        return None


