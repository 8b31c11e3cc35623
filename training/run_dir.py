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

:class:`RunLock` keeps two processes from training in one directory (a sweep whose jobs share a folder fails
loudly instead of corrupting both runs).
"""
from __future__ import annotations

import os
import pathlib
from collections.abc import Callable

import yaml

CONFIG = pathlib.Path(".hydra") / "config.yaml"
OVERRIDES = pathlib.Path(".hydra") / "overrides.yaml"
LOCK = "run.lock"
RUNTIME_KEYS = ("resume", "progress", "num_threads")  # may differ between the launches of one run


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


def stored_config(run_dir) -> dict | None:
    path = pathlib.Path(run_dir) / CONFIG
    return yaml.safe_load(path.read_text()) if path.exists() else None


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
        (run_dir / CONFIG).parent.mkdir(parents=True, exist_ok=True)
        with open(run_dir / CONFIG, "x") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        with open(run_dir / OVERRIDES, "x") as f:
            yaml.safe_dump(list(overrides), f)
        return cfg
    if cfg.get("resume", True) is False:
        raise RunDirError(f"{run_dir} already holds a run and resume=false never reuses a run directory: "
                          "choose a new hydra.run.dir (or hydra.sweep.dir)")
    old = yaml.safe_load((run_dir / OVERRIDES).read_text()) or [] if (run_dir / OVERRIDES).exists() else []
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
    return out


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
    """``run.lock`` holding the training process's pid; a lock whose process is gone is taken over."""

    def __init__(self, run_dir):
        self.path = pathlib.Path(run_dir) / LOCK
        self.held = False

    def __enter__(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                pid = _read_pid(self.path)
                if pid is not None and pid != os.getpid() and _alive(pid):
                    raise RunDirError(f"another process (pid {pid}) is training in {self.path.parent}; "
                                      "two runs never share a directory") from None
                self.path.unlink(missing_ok=True)           # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            self.held = True
            return self
        raise RunDirError(f"could not take {self.path}")

    def __exit__(self, *exc) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def _read_pid(path) -> int | None:
    try:
        return int(pathlib.Path(path).read_text().strip())
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
