"""The compact on-disk form of :class:`cellworld.trajectory.Trajectories` (format version 3; 2 still read).

Version 1 stored every tensor whole: [E, T] padding included, flags as one byte each, floats as float32; an
evaluation of 30 episodes × 300 steps took 775 KB. Version 2 stored it in 221 KB with every tensor exact and in
124 KB with float16 approximations; version 3 in 40–65 KB with the evaluation rollouts' grid approximations
(≈ 5–7 bytes per valid state, most of them the prey's exact x, y where it moved):

* only the valid states (``mask``) of per-step keys, when the padding is the canonical one (zeros, False, -1 for
  an integer ``action``; else the key is stored whole); ``mask`` and ``done`` are rebuilt from ``length`` when
  they are what :func:`cellworld.trajectory.from_episodes` makes (else they are stored as bits);
* flags as bits; integers in the smallest signed type that holds their range (restored to their dtype);
* each exact float column as one of: a copy of an earlier column (``observation``'s fields 0–1 are the prey's
  x, y, bit for bit); the integer difference of its bits from a :data:`PREDICTORS` prediction (``observation``'s
  goal distance from the prey x, y); a column that follows an approximate one on its non-zero entries plus a
  bitmap (``observation``'s shown-predator fields follow ``predator_pose``, field 2 the prey heading); its
  values only where they change from the row before plus a bitmap (a waiting prey keeps its pose); only the
  non-zero entries plus a bitmap when most are zero; raw values byte-plane shuffled;
* each approximate column (:data:`APPROXIMATE_ROLLOUT`) as integers on a fixed grid, ``round(value / step)``,
  coded as they are, by their steps or by their steps' changes (whichever has the least entropy: a path is
  smooth), zigzag-mapped to the smallest unsigned type; a continuous action's wait field as one bit;
* all of it in one LZMA stream (a ``uint8`` tensor; a part equal to an earlier one stored once), with the field
  layout and the metadata as LZMA-compressed JSON.

Every key is restored **bit for bit** except the columns a writer names in ``approximate`` and the columns that
follow them. For evaluation rollouts (:data:`APPROXIMATE_ROLLOUT`) those are what only rendering reads: the
predator pose (x, y within 0.001 arena units, heading within 0.7°), the prey heading (within 0.7°; the prey's
x, y, which every metric reads, stay exact) and a continuous action (x, y within 0.004; the wait field as 1 or 0;
on a waiting row the env ignores x, y, which are not kept: 0). The predator's spawn cell (its pose at t = 0, a
cell centre) is what the spawn statistics read, and a 0.001 grid keeps it. ``approximate`` may also name keys
(version 2's form): their every column is rounded to float16. The file stays one ``torch.save`` dict loadable
with ``weights_only=True``. :func:`encode` checks its own output: decoding it must give the input (the
approximated columns: their grid or float16 values) bit for bit, else it raises.
"""
from __future__ import annotations

import hashlib
import json
import lzma
import math

import numpy as np
import torch

from cellworld.constants import GOAL_XY

VERSION = 3
#: the versions :func:`decode` reads (a version-2 file uses a subset of version 3's entries)
VERSIONS = (2, 3)
#: how a column is stored approximately: ``"float16"`` (rounded to float16), a grid step (``round(v / step)``
#: kept as an integer, restored as ``step × integer``: an error ≤ step / 2) or ``"wait"`` (a continuous action's
#: wait field, kept as ``v > 0.5`` and restored as 1.0 or 0.0: the env reads nothing else of it; on a waiting row
#: the key's other grid columns, which the env ignores, are not kept and restored as 0)
GRID_XY = 2.0 ** -9            # arena units: 0.002, a pixel of a 500-pixel drawing of the arena
GRID_HEADING = 2 * math.pi / 256   # rad: 1.4 degrees
GRID_ACTION = 2.0 ** -7        # arena units: 0.008, a sixth of a cell (the env snaps x, y to a cell)
#: what evaluation rollouts store approximately, column by column (None: bit for bit): only rendering reads these
#: columns, no metric does (the metrics read the prey's x, y, the flags, the lengths and the predator's spawn
#: cell at t = 0, a cell centre, which a grid of 0.002 keeps)
APPROXIMATE_ROLLOUT = {"predator_pose": (GRID_XY, GRID_XY, GRID_HEADING),
                       "prey_pose": (None, None, GRID_HEADING),
                       "action": (GRID_ACTION, GRID_ACTION, "wait")}


def _goal_distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance of (x, y) to the goal, in float64 (IEEE operations only: the same bits on every machine)."""
    return np.sqrt((x.astype(np.float64) - GOAL_XY[0]) ** 2 + (y.astype(np.float64) - GOAL_XY[1]) ** 2)


#: predictions of a float column from other columns (name -> (source columns, function)): a column that a
#: prediction matches on most rows is stored as the integer difference of its bits from the prediction's
#: (``observation``'s goal distance from ``prey_pose`` x, y: 84 % of the rows exactly, the others within 2 ulp)
PREDICTORS = {"goal_distance": ((("prey_pose", 0), ("prey_pose", 1)), _goal_distance)}

_LZMA = {"format": lzma.FORMAT_XZ, "preset": 9 | lzma.PRESET_EXTREME}


def tensor_digest(t: torch.Tensor) -> str:
    """SHA-256 of a tensor's dtype, shape and bytes: what a conversion must keep (``scripts/compact_trajectories.py``
    records it for the committed files, ``tests/test_trajectory_codec.py`` checks it)."""
    h = hashlib.sha256(f"{t.dtype}{tuple(t.shape)}".encode())
    h.update(_np(t).tobytes())
    return h.hexdigest()


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().contiguous().numpy()


def _shuffle(a: np.ndarray) -> bytes:
    """The bytes of 1-D ``a`` grouped by byte plane (all first bytes, then all second bytes, ...): float bits
    that share their sign/exponent compress far better that way."""
    return a.view(np.uint8).reshape(a.size, a.itemsize).T.tobytes()


def _unshuffle(raw: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    size = np.dtype(dtype).itemsize
    return np.frombuffer(raw, np.uint8).reshape(size, n).T.copy().view(dtype).reshape(n)


def _bits(raw: bytes, n: int) -> np.ndarray:
    """The ``n`` flags packed in ``raw`` (``np.packbits`` order)."""
    return np.unpackbits(np.frombuffer(raw, np.uint8), count=n).astype(bool)


def _int_type(a: np.ndarray) -> np.dtype:
    """The smallest signed integer type holding every value of ``a``."""
    lo, hi = (int(a.min()), int(a.max())) if a.size else (0, 0)
    for t in (np.int8, np.int16, np.int32):
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            return np.dtype(t)
    return np.dtype(np.int64)


class _Writer:
    """The payload's parts; a part equal to an earlier one (a bitmap that several columns share: the shown
    predator fields' non-zero rows are the visibility flags) is stored once, both entries pointing at it."""

    def __init__(self):
        self.parts: list[bytes] = []
        self.offset = 0
        self.seen: dict[bytes, list[int]] = {}

    def put(self, raw: bytes) -> list[int]:
        if raw in self.seen:
            return list(self.seen[raw])
        self.parts.append(raw)
        self.offset += len(raw)
        self.seen[raw] = [self.offset - len(raw), len(raw)]
        return list(self.seen[raw])


def _pad_value(key: str, t: torch.Tensor):
    return -1 if key == "action" and not t.dtype.is_floating_point and t.dtype != torch.bool else 0


def _predict(col, bits, steps, mask, exact_cols, w) -> dict | None:
    """The ``predict`` entry of float column ``col`` (its rows; ``bits`` their bit patterns) if a
    :data:`PREDICTORS` prediction from already stored exact columns matches at least half of them, else None."""
    for name, (sources, fn) in PREDICTORS.items():
        refs = []
        for key, c in sources:
            src = steps.get(key)
            if src is None or src.dim() != 3 or src.shape[-1] <= c or src.dtype != torch.float32:
                break
            want = _np(src[mask][:, c] if mask is not None else src.reshape(-1, src.shape[-1])[:, c])
            ref = next(((k, j) for k, j, x in exact_cols if x.dtype == want.dtype and x.shape == want.shape
                        and np.array_equal(x.view(np.uint32), want.view(np.uint32))), None)
            if ref is None:
                break
            refs.append((ref, want))
        else:
            if col.dtype != np.float32:
                continue
            pred = fn(*(x for _, x in refs)).astype(np.float32)
            diff = bits.astype(np.int64) - pred.view(np.uint32).astype(np.int64)
            if (diff == 0).mean() >= 0.5:
                it = _int_type(diff)
                return {"predict": name, "from": [list(r) for r, _ in refs], "store": it.name,
                        "at": w.put(_shuffle(diff.astype(it)))}
    return None


def _specs(approximate, key: str, width: int) -> list:
    """How each of ``key``'s ``width`` float columns is stored (None: bit for bit; see :data:`APPROXIMATE_ROLLOUT`).
    ``approximate``: a mapping key -> one entry per column, or keys (every column of each as float16)."""
    if isinstance(approximate, dict):
        got = tuple(approximate.get(key) or ())
        return [got[c] if c < len(got) else None for c in range(width)]
    return ["float16" if key in approximate else None] * width


def _zigzag(d: np.ndarray) -> np.ndarray:
    """Signed int64 -> unsigned (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...): small magnitudes, small codes."""
    z = (d << 1) ^ (d >> 63)
    hi = int(z.view(np.uint64).max()) if z.size else 0
    t = next(t for t in (np.uint8, np.uint16, np.uint32, np.uint64) if hi <= np.iinfo(t).max)
    return z.view(np.uint64).astype(t)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    z = z.astype(np.uint64)
    return ((z >> np.uint64(1)).astype(np.int64)) ^ -((z & np.uint64(1)).astype(np.int64))


def _entropy(q: np.ndarray) -> float:
    """Order-0 entropy of integers ``q`` (bits in all): what an entropy coder would need, to choose a coding."""
    if not q.size:
        return 0.0
    _, n = np.unique(q, return_counts=True)
    return float(-(n * np.log2(n / q.size)).sum())


def _on_grid(q: np.ndarray, step: float, dtype) -> np.ndarray:
    """The values of grid indices ``q`` (``step × q`` in float64, rounded once to ``dtype``)."""
    return (q.astype(np.float64) * step).astype(dtype)


def _grid_ok(col: np.ndarray, step) -> bool:
    """Whether float column ``col`` can go on a grid of ``step``: finite values within 2**50 steps."""
    return (isinstance(step, float) and step > 0 and col.dtype.kind == "f" and bool(np.isfinite(col).all())
            and (not col.size or float(np.abs(col.astype(np.float64)).max()) / step < 2.0 ** 50))


def encode(blob: dict, approximate=()) -> dict:
    """The version-3 dict of a version-1 blob (``batch_size``, ``tensors``, ``episode_tensors``, ``meta``; as
    :meth:`Trajectories.save` builds it); ``approximate``: which float columns are stored approximately (a mapping
    as :data:`APPROXIMATE_ROLLOUT`, or keys whose every column is stored as float16)."""
    if not isinstance(approximate, dict):
        approximate = tuple(approximate)
    e, t = blob["batch_size"]
    steps, eps = blob["tensors"], blob["episode_tensors"]
    mask, length = steps["mask"], eps["length"]
    w = _Writer()
    fields, exact_cols = [], []   # exact_cols: (key, column index, np values) of exact float columns, for copies
    ar = torch.arange(t).unsqueeze(0)
    canonical_mask = bool(torch.equal(mask, ar <= length.unsqueeze(1)))
    canonical_done = "done" in steps and bool(torch.equal(steps["done"], ar == length.unsqueeze(1)))
    approx_cols = {}              # (key, column) -> (original, restored) float values on the stored rows
    expected = {"tensors": {}, "episode_tensors": {}}    # what decoding must give back, bit for bit
    approx_keys = [k for k in steps.keys() if any(x is not None for x in _specs(approximate, k, 1 << 16))]
    ordered = [("episodes", k) for k in eps.keys()] + [("steps", k) for k in approx_keys]
    ordered += [("steps", k) for k in steps.keys() if k not in approx_keys]
    for group, key in ordered:
        tensors = eps if group == "episodes" else steps
        v = tensors[key]
        want = v.clone()
        expected["episode_tensors" if group == "episodes" else "tensors"][key] = want
        spec = {"key": key, "group": group, "dtype": str(v.dtype).removeprefix("torch."), "shape": list(v.shape)}
        fields.append(spec)
        if group == "steps" and ((key == "mask" and canonical_mask) or (key == "done" and canonical_done)):
            spec["how"] = "from_length"
            continue
        valid = group == "steps" and canonical_mask and key != "mask"
        if valid:
            pad = _pad_value(key, v)
            valid = bool((v[~mask] == pad).all()) and not (v.dtype.is_floating_point and
                                                           bool(torch.signbit(v[~mask]).any()))
        spec["rows"] = "valid" if valid else "all"
        rows = v[mask] if valid else v.reshape((e * t,) + tuple(v.shape[2:])) if group == "steps" else v
        a = _np(rows).reshape(rows.shape[0], -1) if rows.dim() > 1 else _np(rows).reshape(-1, 1)
        if v.dtype == torch.bool:
            spec["how"] = "bits"
            spec["at"] = w.put(np.packbits(a.reshape(-1)).tobytes())
        elif not v.dtype.is_floating_point:
            it = _int_type(a)
            spec["how"], spec["store"] = "int", it.name
            spec["at"] = w.put(_shuffle(a.reshape(-1).astype(it)))
        else:
            spec["how"] = "columns"
            how = _specs(approximate, key, a.shape[1]) if group == "steps" else [None] * a.shape[1]
            waiting = None
            if "wait" in how:
                waiting = a[:, how.index("wait")] > 0.5
                spec["waiting"] = w.put(np.packbits(waiting).tobytes())
            cols = []
            exp_rows = np.array(a)
            for c in range(a.shape[1]):
                col = np.ascontiguousarray(a[:, c])
                bits = col.view(np.dtype(f"u{col.itemsize}"))
                kind = how[c]
                if kind == "wait":
                    cols.append({"waiting": True})
                    exp_rows[:, c] = waiting.astype(col.dtype)
                    approx_cols[(key, c)] = (col, exp_rows[:, c].copy())
                    continue
                if kind is not None and kind != "float16" and _grid_ok(col, kind):
                    kept = np.ones(col.size, bool) if waiting is None else ~waiting
                    q = np.round(col[kept].astype(np.float64) / kind).astype(np.int64)
                    # noisy values (an action) as they are; a path by its steps, or its steps' changes
                    diffs = [q, np.diff(q, prepend=np.int64(0))]
                    diffs.append(np.diff(diffs[1], prepend=np.int64(0)))
                    order = min(range(3), key=lambda k: _entropy(diffs[k]))
                    z = _zigzag(diffs[order])
                    entry = {"grid": kind, "order": order, "store": z.dtype.name, "n": int(z.size),
                             "at": w.put(_shuffle(z))}
                    if waiting is not None:
                        entry["skip_waiting"] = True
                    cols.append(entry)
                    back = np.zeros(col.size, col.dtype)
                    back[kept] = _on_grid(q, kind, col.dtype)
                    exp_rows[:, c] = back
                    approx_cols[(key, c)] = (col, back)
                    continue
                if kind is not None:      # float16 (or a column a grid cannot hold)
                    approx_cols[(key, c)] = (col, col.astype(np.float16).astype(col.dtype))
                    col = col.astype(np.float16)
                    exp_rows[:, c] = col
                    bits = col.view(np.uint16)
                follow = None if kind is not None else next(
                    ((k, j) for (k, j), (y, _) in approx_cols.items()
                     if y.dtype == col.dtype and y.shape == col.shape and bits.any()
                     and np.array_equal(np.where(bits != 0, y, 0).view(bits.dtype), bits)), None)
                if follow is not None:   # ``col`` is an approximate column on its non-zero support
                    cols.append({"follow": list(follow), "nonzero": w.put(np.packbits(bits != 0).tobytes())})
                    exp_rows[:, c] = np.where(bits != 0, approx_cols[follow][1], 0)
                    continue
                src = None if kind is not None else next(((k, j) for k, j, x in exact_cols
                                                          if x.dtype == col.dtype and x.shape == col.shape
                                                          and np.array_equal(x.view(bits.dtype), bits)), None)
                if src is not None:
                    cols.append({"copy": list(src)})
                    continue
                predicted = None if kind is not None else _predict(col, bits, steps, mask if valid else None,
                                                                   exact_cols, w)
                if kind is None:
                    exact_cols.append((key, c, col))
                if predicted is not None:
                    cols.append(predicted)
                    continue
                nz = bits != 0
                same = np.zeros(col.size, bool)
                same[1:] = bits[1:] == bits[:-1]
                entry = {"store": col.dtype.name}
                if nz.mean() < 0.5:
                    entry["nonzero"] = w.put(np.packbits(nz).tobytes())
                    col = col[nz]
                elif same.mean() >= 0.1:    # a prey that waits: store the values where they change
                    entry["changed"] = w.put(np.packbits(~same).tobytes())
                    col = col[~same]
                entry["n"] = int(col.size)
                entry["at"] = w.put(_shuffle(col))
                cols.append(entry)
            spec["columns"] = cols
            exp = torch.from_numpy(exp_rows).reshape(rows.shape).to(v.dtype)
            if valid:
                want[mask] = exp
            else:
                want.copy_(exp.reshape(v.shape))
    payload = b"".join(w.parts)
    meta = json.dumps(blob["meta"], separators=(",", ":")).encode()
    layout = json.dumps({"fields": fields, "order": list(steps.keys())}, separators=(",", ":")).encode()
    out = {"format": blob["format"], "version": VERSION, "batch_size": [e, t],
           "layout_json": torch.frombuffer(bytearray(lzma.compress(layout, **_LZMA)), dtype=torch.uint8),
           "payload": torch.frombuffer(bytearray(lzma.compress(payload, **_LZMA)), dtype=torch.uint8),
           "meta_json": torch.frombuffer(bytearray(lzma.compress(meta, **_LZMA)), dtype=torch.uint8),
           "approximate": [k for k in (approx_keys if isinstance(approximate, dict) else approximate)
                           if k in steps or k in eps]}
    back = decode(out)
    for group in ("tensors", "episode_tensors"):
        if list(back[group]) != list(blob[group]):
            raise AssertionError(f"trajectory codec: the keys of {group!r} do not decode in their order")
        for key, want in expected[group].items():
            got = back[group][key]
            if got.dtype != want.dtype or got.shape != want.shape or _np(got).tobytes() != _np(want).tobytes():
                raise AssertionError(f"trajectory codec: {key!r} does not decode to what was encoded")
    if json.dumps(back["meta"], sort_keys=True) != json.dumps(blob["meta"], sort_keys=True):   # NaN-safe
        raise AssertionError("trajectory codec: the metadata does not decode to what was encoded")
    return out


#: the tensor dtypes a file may name
_DTYPES = {str(d).removeprefix("torch."): d for d in (torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32,
                                                      torch.int64, torch.float16, torch.float32, torch.float64)}
_STORES = {"int8", "int16", "int32", "int64", "float16", "float32", "float64"}
_USTORES = {"uint8", "uint16", "uint32", "uint64"}


def decode(packed: dict) -> dict:
    """The version-1 blob (``batch_size``, ``tensors``, ``episode_tensors``, ``meta``) of a version-2 or -3
    dict; ValueError if it is malformed."""
    try:
        return _decode(packed)
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError, OverflowError,
            lzma.LZMAError) as err:
        raise ValueError(f"corrupted version-{packed.get('version')} trajectory data "
                         f"({type(err).__name__}: {err})") from err


def _decode(packed: dict) -> dict:
    e, t = packed["batch_size"]
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (e, t)):
        raise ValueError(f"batch_size must be two non-negative integers, got {packed['batch_size']!r}")
    payload = lzma.decompress(packed["payload"].numpy().tobytes())
    meta = json.loads(lzma.decompress(packed["meta_json"].numpy().tobytes()))
    if "layout_json" in packed:     # version 3: the fields' layout compressed beside the metadata
        layout = json.loads(lzma.decompress(packed["layout_json"].numpy().tobytes()))
    else:                           # version 2: as plain lists and dicts
        layout = {"fields": packed["fields"], "order": packed.get("order")}
    fields = layout["fields"]

    def take(at, size):
        lo, n = at
        if lo < 0 or n != size or lo + n > len(payload):
            raise ValueError(f"a field's bytes [{lo}, {lo + n}) do not fit the payload ({len(payload)} bytes) "
                             f"or its size ({size} bytes)")
        return payload[lo:lo + n]

    def store(name):
        if name not in _STORES:
            raise ValueError(f"unknown storage type {name!r}")
        return np.dtype(name)

    def _ustore(name):
        if name not in _USTORES:
            raise ValueError(f"unknown storage type {name!r}")
        return np.dtype(name)

    out = {"tensors": {}, "episode_tensors": {}}
    done_cols: dict[tuple[str, int], np.ndarray] = {}
    for spec in fields:
        key, shape, dtype = spec["key"], tuple(spec["shape"]), _DTYPES[spec["dtype"]]
        group = "tensors" if spec["group"] == "steps" else "episode_tensors"
        if spec["how"] == "from_length":
            lengths = out["episode_tensors"]["length"]
            ar = torch.arange(t).unsqueeze(0)
            out[group][key] = ar <= lengths.unsqueeze(1) if key == "mask" else ar == lengths.unsqueeze(1)
            continue
        valid = spec.get("rows") == "valid"
        if valid:
            if "length" not in out["episode_tensors"]:
                raise ValueError(f"{key!r} is stored on the valid states but no 'length' precedes it")
            mask = torch.arange(t).unsqueeze(0) <= out["episode_tensors"]["length"].unsqueeze(1)
            n = int(mask.sum())
        else:
            n = e * t if spec["group"] == "steps" else e
        inner = shape[2:] if spec["group"] == "steps" else shape[1:]
        width = int(np.prod(inner)) if inner else 1
        if spec["how"] == "bits":
            a = _bits(take(spec["at"], -(-n * width // 8)), n * width)
            rows = torch.from_numpy(a.reshape(n, width))
        elif spec["how"] == "int":
            a = _unshuffle(take(spec["at"], n * width * store(spec["store"]).itemsize), store(spec["store"]), n * width)
            rows = torch.from_numpy(a.astype(np.int64)).to(dtype).reshape(n, width)
        else:
            np_dtype = torch.empty(0, dtype=dtype).numpy().dtype
            cols = []

            def waiting(spec=spec, n=n):
                """The key's waiting rows (a continuous action's wait field > 0.5)."""
                return _bits(take(spec["waiting"], -(-n // 8)), n)
            for c, entry in enumerate(spec["columns"]):
                if "copy" in entry:
                    col = done_cols[tuple(entry["copy"])]
                elif "predict" in entry:
                    _, fn = PREDICTORS[entry["predict"]]
                    pred = fn(*(done_cols[tuple(r)] for r in entry["from"])).astype(np.float32)
                    diff = _unshuffle(take(entry["at"], n * store(entry["store"]).itemsize), store(entry["store"]),
                                      n).astype(np.int64)
                    col = (pred.view(np.uint32).astype(np.int64) + diff).astype(np.uint32).view(np.float32)
                    col = col.astype(np_dtype)
                    done_cols[(key, c)] = col
                elif "follow" in entry:
                    nz = _bits(take(entry["nonzero"], -(-n // 8)), n)
                    col = np.where(nz, done_cols[tuple(entry["follow"])], 0).astype(np_dtype)
                elif "waiting" in entry:
                    col = waiting().astype(np_dtype)
                    done_cols[(key, c)] = col
                elif "grid" in entry:
                    step = entry["grid"]
                    if not isinstance(step, float) or not step > 0:
                        raise ValueError(f"{key!r}: grid step {step!r} is not a positive float")
                    sd = _ustore(entry["store"])
                    q = _unzigzag(_unshuffle(take(entry["at"], entry["n"] * sd.itemsize), sd, entry["n"]))
                    order = entry["order"]
                    if order not in (0, 1, 2):
                        raise ValueError(f"{key!r}: grid order {order!r} is not 0, 1 or 2")
                    for _ in range(order):
                        q = np.cumsum(q)
                    kept = ~waiting() if entry.get("skip_waiting") else np.ones(n, bool)
                    if int(kept.sum()) != entry["n"]:
                        raise ValueError(f"{key!r}: the kept-rows bitmap does not match the stored values")
                    col = np.zeros(n, np_dtype)
                    col[kept] = _on_grid(q, step, np_dtype)
                    done_cols[(key, c)] = col
                else:
                    sd = store(entry["store"])
                    vals = _unshuffle(take(entry["at"], entry["n"] * sd.itemsize), sd, entry["n"])
                    if "nonzero" in entry or "changed" in entry:
                        which = "nonzero" if "nonzero" in entry else "changed"
                        nz = _bits(take(entry[which], -(-n // 8)), n)
                        if int(nz.sum()) != entry["n"] or (which == "changed" and n and not nz[0]):
                            raise ValueError(f"{key!r}: the {which} bitmap does not match the stored values")
                        col = np.zeros(n, sd)
                        col[nz] = vals
                        if which == "changed":   # a row not marked repeats the row before it
                            col = col[np.maximum.accumulate(np.where(nz, np.arange(n), 0))]
                    else:
                        col = vals
                    col = col.astype(np_dtype)
                    done_cols[(key, c)] = col
                cols.append(col)
            rows = torch.from_numpy(np.stack(cols, 1) if cols else np.zeros((n, 0), np_dtype))
        rows = rows.reshape((n,) + inner) if spec["group"] == "steps" or inner else rows.reshape(n)
        if valid:
            full = torch.full(shape, _pad_value(key, rows), dtype=dtype)
            full[mask] = rows
        else:
            full = rows.reshape(shape)
        out[group][key] = full
    steps = {k: out["tensors"][k] for k in layout.get("order") or [s["key"] for s in fields if s["group"] == "steps"]}
    return {"format": packed.get("format"), "version": VERSION, "batch_size": [e, t], "tensors": steps,
            "episode_tensors": out["episode_tensors"], "meta": meta}
