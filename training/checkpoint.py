"""Checkpoint files that never run code: tensors and plain containers only, loaded with ``weights_only=True``.

A run directory may come from someone else, and a full unpickling load would run whatever code
its ``checkpoint.pt`` holds. So :func:`save_checkpoint` refuses a state with anything but tensors, ``None``,
``bool``/``int``/``float``/``str``, ``torch.dtype``/``torch.Size`` and ``dict``/``list``/``tuple`` of these
(naming the first offending entry), writes atomically (a kill never leaves half a file), and
:func:`load_checkpoint` reads with ``weights_only=True``. Every failure to read is a :class:`CheckpointError`
naming the file and what to do.
"""
from __future__ import annotations

import os
import re
import pathlib

import torch

_SCALARS = (type(None), bool, int, float, str, torch.dtype, torch.Size)


class CheckpointError(ValueError):
    """A checkpoint cannot be written or read safely (non-plain content, corrupt or truncated file)."""


def non_plain(obj, where: str = "state") -> str | None:
    """The key path of the first entry of ``obj`` that is not a tensor or plain container (None: all plain).

    Iterative and linear: a container reached twice (shared references, e.g. a config read from YAML anchors) is
    visited once, so nine-fold nested aliases cost what their distinct objects cost, not 9^depth."""
    stack, seen = [(where, obj)], set()
    while stack:
        where, obj = stack.pop()
        if isinstance(obj, torch.Tensor):
            if type(obj) not in (torch.Tensor, torch.nn.Parameter):
                return f"{where} ({type(obj).__name__})"
        elif isinstance(obj, _SCALARS):
            continue
        elif isinstance(obj, (dict, list, tuple)):
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            if isinstance(obj, dict):
                for k in obj:
                    if not isinstance(k, (str, int)):
                        return f"{where} key {k!r} ({type(k).__name__})"
                items = [(f"{where}[{k!r}]", v) for k, v in obj.items()]
            else:
                items = [(f"{where}[{i}]", v) for i, v in enumerate(obj)]
            stack += reversed(items)
        else:
            return f"{where} ({type(obj).__module__}.{type(obj).__qualname__})"
    return None


def first_difference(expected, got, where: str = "state") -> str | None:
    """Where ``got`` first differs in structure from ``expected`` (a state this run would write): a missing key,
    another container type or length, a tensor of another shape or dtype; None if the structures agree. Scalars
    and keys only ``got`` has (an optimiser's per-parameter state, filled in by training) are not compared, nor
    the shape where ``expected`` holds an empty tensor (a buffer sized on first use, e.g. the planner's mean)."""
    stack = [(where, expected, got)]
    while stack:
        where, a, b = stack.pop()
        if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
            if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
                return f"{where}: {type(b).__name__} where this run has {type(a).__name__}"
            if (a.shape != b.shape and a.numel() > 0) or a.dtype != b.dtype:  # an empty tensor: sized lazily
                return f"{where}: shape {list(b.shape)} {b.dtype} where this run has {list(a.shape)} {a.dtype}"
        elif isinstance(a, dict):
            if not isinstance(b, dict):
                return f"{where}: {type(b).__name__} where this run has a dict"
            missing = [k for k in a if k not in b]  # extra keys are allowed: an optimiser's state fills in
            if missing:
                return f"{where}: missing {missing[:5]}"
            stack += reversed([(f"{where}[{k!r}]", a[k], b[k]) for k in a])
        elif isinstance(a, (list, tuple)):
            if not isinstance(b, (list, tuple)) or len(a) != len(b):
                return f"{where}: {type(b).__name__} of {len(b) if isinstance(b, (list, tuple)) else '-'} items " \
                       f"where this run has {len(a)}"
            stack += reversed([(f"{where}[{i}]", x, y) for i, (x, y) in enumerate(zip(a, b))])
    return None


_MISFIT = ("it was written by another config or version of the code: resume it with its own, or start a new run")


def check_fits(path, expected: dict, got: dict, deep=("agent",)) -> None:
    """Refuse (:class:`CheckpointError` naming the file and the first differing key or shape) a checkpoint that
    lacks a part of ``expected`` (the state this run would write) or whose ``deep`` parts differ in structure:
    some ``load_state_dict`` methods accept a tensor of another shape without a word."""
    missing = [k for k in expected if k not in got]
    if missing:
        raise CheckpointError(f"{path}: does not fit this run: missing part(s) {missing}; {_MISFIT}")
    for k in deep:
        where = first_difference(expected[k], got[k], f"state[{k!r}]")
        if where:
            raise CheckpointError(f"{path}: does not fit this run at {where}; {_MISFIT}")


def mismatch(path, error: Exception) -> CheckpointError:
    """The error for a checkpoint part that its ``load_state_dict`` refused: the file and the code's message."""
    text = (str(error).strip().splitlines() or [""])[0][:200]
    return CheckpointError(f"{path}: does not fit this run ({type(error).__name__}: {text}); {_MISFIT}")


def save_checkpoint(path, state: dict) -> pathlib.Path:
    """Write ``state`` (tensors and plain containers only, else :class:`CheckpointError`) atomically to ``path``."""
    path = pathlib.Path(path)
    bad = non_plain(state)
    if bad:
        raise CheckpointError(f"{path}: refusing to save a checkpoint holding {bad}: checkpoints hold tensors and "
                              "plain containers only (convert it with .tolist(), dict(...) or state_dict())")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path, map_location=None) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` with ``weights_only=True`` (no code is unpickled)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint file")
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001: torch raises pickle, zip, runtime and OS errors alike
        text = str(e)
        unsafe = re.search(r"(unsupported GLOBAL|Unsupported global)[^\n]*", text)
        if unsafe:
            raise CheckpointError(
                f"{path}: refused: it holds objects other than tensors and plain containers, which could run code "
                f"when loaded ({unsafe.group(0)}). Do not load it unless you trust whoever wrote it; retrain, or "
                "re-save the state from a trusted copy with training.checkpoint.save_checkpoint") from None
        lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("Check the documentation")]
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: "
                              f"{(lines[-1] if lines else '')[:200]}); the file is corrupt or truncated: restore it "
                              "from a copy, or delete it to start the run afresh") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: a checkpoint must hold a dict, got {type(state).__name__}")
    return state
