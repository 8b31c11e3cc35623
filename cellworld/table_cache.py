"""On-disk cache of a world's tables: computed ones, so that only the first build of a world on a machine pays for
them, and the lab's published ones imported by :mod:`cellworld.import_tables`.

What is cached: the tables :func:`cellworld.world._load_world` computes rather than reads from package data: the
next-hop table and cell visibility graph (worlds whose ``tables_source`` starts with ``"computed"``; the shipped
and imported published tables are never copied), the nearest-free-cell lookup ``snap_free`` (where not shipped)
and the LOS candidates. The cheap derived tables (waypoints, spawn cells) are rebuilt from them on every load.
A computed entry holding more tables than a load asks for (a world computed before its tables were imported)
serves the ones asked for.

Imported published tables (:func:`store_published`, :func:`load_published`) live beside them as
``<world>-published-v<PUBLISHED_FORMAT>.npz``: the next-hop table and visibility graph packed as above plus
``source``, a JSON record of where they came from (files, sha256 checksums, import time and checks). They are
data, not derived from the code, so their name carries no code hash: they survive upgrades of micebench.

Where: ``$MICEBENCH_CACHE_DIR/world_tables/`` (default ``$XDG_CACHE_HOME/micebench/world_tables/`` or
``~/.cache/micebench/world_tables/``), one compressed ``.npz`` of computed tables per world named
``<world>-<hash>.npz``: int16 cell ids, visibility bit-packed along the destination. The hash covers the source
files that build the tables (``lab_tables.py``, ``world.py``, ``geometry.py``), their inputs in package data
(``worlds.json``: occluded cells and lab cell locations; ``lookup.npz``: the shipped lookups) and the numpy and
torch versions, so any change there selects a new file (stale ones are simply never read again).

Safety: a cache directory not owned by the current user, or writable by its group or by others, is refused (one
warning, then the tables are computed as if there were no cache); entries are loaded without pickle and validated
(keys, shapes, dtypes, value ranges and the invariants of each table) and any problem means recomputing and
rewriting the entry; entries are written to a temporary file in the same directory and renamed into place, so a
reader never sees a partial file. A directory that cannot be created or written only means no caching.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import pathlib
import stat
import tempfile
import warnings

import numpy as np
import torch

from .geometry import grid_coordinates

#: bump when the layout of an entry changes
FORMAT = 1
#: bump when the layout of an imported (published) entry changes; entries of other versions are never read
PUBLISHED_FORMAT = 1
_SOURCES = ("lab_tables.py", "world.py", "geometry.py", "data/worlds.json", "data/lookup.npz")
_N = 331
_LOOKUP = 1000
_warned: set[str] = set()


def cache_dir() -> pathlib.Path:
    """The directory of cached world tables (see the module docstring)."""
    from .kernel.build import cache_dir as base  # the package-wide cache root, shared with the compiled kernel
    return base() / "world_tables"


@functools.lru_cache(maxsize=1)
def _code_digest() -> bytes:
    from importlib import resources
    h = hashlib.sha256(f"format {FORMAT}; numpy {np.__version__}; torch {torch.__version__}".encode())
    for name in _SOURCES:
        file = resources.files("cellworld")
        for part in name.split("/"):
            file = file / part
        h.update(name.encode() + b"\0" + file.read_bytes())
    return h.digest()


def entry_name(name: str) -> str:
    """File name of world ``name``'s entry."""
    digest = hashlib.sha256(_code_digest() + name.encode()).hexdigest()[:20]
    return f"{name}-{digest}.npz"


def _safe_dir(create: bool) -> pathlib.Path | None:
    """The cache directory if it is safe to use (created with mode 0700 if ``create``), else None."""
    path = cache_dir()
    try:
        if create:
            path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.stat(path)
    except OSError:
        return None
    problem = None
    if not stat.S_ISDIR(st.st_mode):
        problem = "is not a directory"
    elif hasattr(os, "getuid") and st.st_uid != os.getuid():
        problem = f"is owned by uid {st.st_uid}, not by the current user (uid {os.getuid()})"
    elif st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        problem = f"is writable by other users (mode {stat.S_IMODE(st.st_mode):o})"
    if problem is not None:
        _warn_once(str(path), f"not using the world-table cache {path}: it {problem}; computing the tables instead "
                              "(set MICEBENCH_CACHE_DIR to a private directory to cache them)")
        return None
    return path


def _warn_once(key: str, message: str) -> None:
    """One RuntimeWarning per ``key`` (a path) and process, pointing at the caller of the table loader."""
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, RuntimeWarning, stacklevel=5)


def published_entry_name(name: str) -> str:
    """File name of world ``name``'s imported published tables."""
    return f"{name}-published-v{PUBLISHED_FORMAT}.npz"


def load(file_name: str, occluded: torch.Tensor, keys: tuple[str, ...]) -> dict[str, torch.Tensor] | None:
    """The cached tables ``keys`` (long / bool tensors) of an entry, or None when missing, unsafe or invalid."""
    path = _safe_dir(create=False)
    if path is None or not (path / file_name).is_file():
        return None
    try:
        with np.load(path / file_name, allow_pickle=False) as f:
            if not set(keys) <= set(f.files):
                return None
            raw = {k: f[k] for k in keys}
        return _validate(raw, occluded)
    except Exception:  # a truncated or corrupted file: zipfile, zlib, format and value errors alike
        return None


def load_published(name: str, occluded: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict] | None:
    """World ``name``'s imported published tables (``next_hop``, ``visibility``) and their source record, or None
    when there is no valid entry (never imported, unsafe directory, or a file that fails validation)."""
    path = _safe_dir(create=False)
    file = None if path is None else path / published_entry_name(name)
    if file is None or not file.is_file():
        return None
    try:
        with np.load(file, allow_pickle=False) as f:
            source = json.loads(str(f["source"])) if sorted(f.files) == ["next_hop", "source", "visibility"] \
                else {}
            tables = _validate({k: f[k] for k in ("next_hop", "visibility")}, occluded) if source else None
    except Exception:
        tables = None
    if tables is None or source.get("world") != name:
        _warn_once(str(file), f"ignoring the imported tables {file}: the file is damaged or not world {name!r}'s; "
                              "using computed tables (run python -m cellworld.import_tables again)")
        return None
    return tables, source


def store(file_name: str, tables: dict[str, torch.Tensor], extra: dict[str, np.ndarray] | None = None) -> bool:
    """Write an entry atomically; False (and nothing written) when the directory is unsafe or not writable.
    ``extra``: arrays stored as they are (e.g. a 0-d string array)."""
    path = _safe_dir(create=True)
    if path is None:
        return False
    packed = dict(extra or {})
    for k, v in tables.items():
        packed[k] = np.packbits(v.numpy(), axis=1) if k == "visibility" else v.numpy().astype(np.int16)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path, prefix=f".{file_name}-", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **packed)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path / file_name)
        return True
    except Exception:  # full disk, permissions, ...: no cache entry, never a failed load
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        return False


def store_published(name: str, tables: dict[str, torch.Tensor], source: dict) -> pathlib.Path | None:
    """Write world ``name``'s published ``next_hop`` and ``visibility`` with their ``source`` record (JSON); the
    file written, or None when the cache directory is unsafe or not writable."""
    file_name = published_entry_name(name)
    ok = store(file_name, tables, extra={"source": np.array(json.dumps({**source, "world": name}))})
    return cache_dir() / file_name if ok else None


def _validate(raw: dict[str, np.ndarray], occluded: torch.Tensor) -> dict[str, torch.Tensor] | None:
    """Unpack and check an entry; None on the first problem."""
    free = ~occluded
    out = {}
    for k, a in raw.items():
        if k == "visibility":
            if a.dtype != np.uint8 or a.shape != (_N, (_N + 7) // 8):
                return None
            vis = torch.from_numpy(np.unpackbits(a, axis=1, count=_N).astype(bool))
            if not (torch.equal(vis, vis.T) and torch.equal(vis.diagonal(), free)
                    and not bool(vis[occluded].any())):
                return None
            out[k] = vis
            continue
        if a.dtype != np.int16:
            return None
        t = torch.from_numpy(a.astype(np.int64))
        if k == "next_hop":
            if t.shape != (_N, _N) or int(t.min()) < 0 or int(t.max()) >= _N:
                return None
            src = torch.arange(_N).unsqueeze(1).expand(_N, _N)
            stay = occluded.unsqueeze(1) | occluded.unsqueeze(0)
            if not torch.equal(t[stay], src[stay]):  # occluded src or dst: the hop stays on src
                return None
            coords = grid_coordinates()
            d = (coords[t] - coords[src]).abs()
            step = torch.maximum(d[..., 1], (d[..., 0] + d[..., 1]) // 2)  # hex distance of the hop
            if bool((step > 1).any()) or bool(occluded[t[~stay]].any()):
                return None
        elif k == "snap_free":
            if t.shape != (_LOOKUP, _LOOKUP) or int(t.min()) < 0 or int(t.max()) >= _N or bool(occluded[t].any()):
                return None
        elif k == "los_candidates":
            n_occ = int(occluded.sum())
            if t.ndim != 3 or t.shape[:2] != (_N, _N) or t.shape[2] < 1:
                return None
            if int(t.min()) < -1 or int(t.max()) >= n_occ:
                return None
            # ascending occluder indices, then -1 padding
            nxt, cur = t[..., 1:], t[..., :-1]
            if not bool(((nxt > cur) & (cur >= 0) | (nxt == -1)).all()):
                return None
        else:
            return None
        out[k] = t
    return out
