"""The compact on-disk form of :class:`cellworld.trajectory.Trajectories` (format version 2).

Version 1 stored every tensor whole: [E, T] padding included, flags as one byte each, floats as float32; an
evaluation of 30 episodes × 300 steps took 775 KB. Version 2 stores it in 221 KB with every tensor exact and in
124 KB with the evaluation rollouts' approximations (≈ 14 bytes per valid state):

* only the valid states (``mask``) of per-step keys, when the padding is the canonical one (zeros, False, -1 for
  an integer ``action``; else the key is stored whole); ``mask`` and ``done`` are rebuilt from ``length`` when
  they are what :func:`cellworld.trajectory.from_episodes` makes (else they are stored as bits);
* flags as bits; integers in the smallest signed type that holds their range (restored to their dtype);
* each float column as one of: a copy of an earlier column (``prey_pose`` is ``observation``'s fields 0–2, bit
  for bit); the integer difference of its bits from a :data:`PREDICTORS` prediction (``observation``'s goal
  distance from the prey x, y); an approximate column on its non-zero entries plus a bitmap (``observation``'s
  shown-predator fields follow the rounded ``predator_pose``); its raw bits, only the non-zero entries plus a
  bitmap when most are zero; raw values byte-plane shuffled;
* all of it in one LZMA stream (a ``uint8`` tensor), with the metadata as JSON.

Every key is restored **bit for bit** except the ``approximate`` keys a writer names (:data:`APPROXIMATE_ROLLOUT`
for evaluation rollouts: the predator pose and a continuous action, which no metric reads) and the columns that
follow them, whose floats are stored rounded to float16 (relative error ≤ 2⁻¹¹: ≤ 0.0005 arena units for a
position; the committed runs' largest change is 0.016, an unwrapped heading of ~ 30 rad) and restored to their
dtype. The file stays one ``torch.save`` dict loadable with ``weights_only=True``. :func:`encode` checks its own
output: decoding it must give the input (the approximated columns: their float16 rounding) bit for bit, else it
raises.
"""
from __future__ import annotations

import hashlib
import json
import lzma

import numpy as np
import torch

from cellworld.constants import GOAL_XY

VERSION = 2
#: the keys of evaluation rollouts stored rounded to float16: only rendering reads them, no metric does
APPROXIMATE_ROLLOUT = ("predator_pose", "action")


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
    def __init__(self):
        self.parts: list[bytes] = []
        self.offset = 0

    def put(self, raw: bytes) -> list[int]:
        self.parts.append(raw)
        self.offset += len(raw)
        return [self.offset - len(raw), len(raw)]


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


def encode(blob: dict, approximate=()) -> dict:
    """The version-2 dict of a version-1 blob (``batch_size``, ``tensors``, ``episode_tensors``, ``meta``; as
    :meth:`Trajectories.save` builds it); ``approximate``: keys whose floats are stored as float16."""
    approximate = tuple(approximate)
    e, t = blob["batch_size"]
    steps, eps = blob["tensors"], blob["episode_tensors"]
    mask, length = steps["mask"], eps["length"]
    w = _Writer()
    fields, exact_cols = [], []   # exact_cols: (key, column index, np values) of exact float columns, for copies
    ar = torch.arange(t).unsqueeze(0)
    canonical_mask = bool(torch.equal(mask, ar <= length.unsqueeze(1)))
    canonical_done = "done" in steps and bool(torch.equal(steps["done"], ar == length.unsqueeze(1)))
    approx_cols = {}              # (key, column) -> original float values on the stored rows, for followers
    expected = {"tensors": {}, "episode_tensors": {}}    # what decoding must give back, bit for bit
    ordered = [("episodes", k) for k in eps.keys()] + [("steps", k) for k in steps.keys() if k in approximate]
    ordered += [("steps", k) for k in steps.keys() if k not in approximate]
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
            approx = key in approximate
            cols = []
            exp_rows = np.array(a)
            for c in range(a.shape[1]):
                col = np.ascontiguousarray(a[:, c])
                if approx:
                    approx_cols[(key, c)] = col
                    col = col.astype(np.float16)
                    exp_rows[:, c] = col
                bits = col.view(np.dtype(f"u{col.itemsize}"))
                follow = None if approx else next(((k, j) for (k, j), y in approx_cols.items()
                                                   if y.dtype == col.dtype and y.shape == col.shape and bits.any()
                                                   and np.array_equal(np.where(bits != 0, y, 0).view(bits.dtype),
                                                                      bits)), None)
                if follow is not None:   # ``col`` is an approximate column on its non-zero support
                    cols.append({"follow": list(follow), "nonzero": w.put(np.packbits(bits != 0).tobytes())})
                    exp_rows[:, c] = np.where(bits != 0, approx_cols[follow].astype(np.float16).astype(col.dtype), 0)
                    continue
                src = None if approx else next(((k, j) for k, j, x in exact_cols
                                                if x.dtype == col.dtype and x.shape == col.shape
                                                and np.array_equal(x.view(bits.dtype), bits)), None)
                if src is not None:
                    cols.append({"copy": list(src)})
                    continue
                predicted = None if approx else _predict(col, bits, steps, mask if valid else None, exact_cols, w)
                if not approx:
                    exact_cols.append((key, c, col))
                if predicted is not None:
                    cols.append(predicted)
                    continue
                nz = bits != 0
                entry = {"store": col.dtype.name}
                if nz.mean() < 0.5:
                    entry["nonzero"] = w.put(np.packbits(nz).tobytes())
                    col = col[nz]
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
    out = {"format": blob["format"], "version": VERSION, "batch_size": [e, t], "fields": fields,
           "order": list(steps.keys()),
           "payload": torch.frombuffer(bytearray(lzma.compress(payload, **_LZMA)), dtype=torch.uint8),
           "meta_json": torch.frombuffer(bytearray(lzma.compress(meta, **_LZMA)), dtype=torch.uint8),
           "approximate": [k for k in approximate if k in steps or k in eps]}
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


def decode(packed: dict) -> dict:
    """The version-1 blob (``batch_size``, ``tensors``, ``episode_tensors``, ``meta``) of a version-2 dict;
    ValueError if it is malformed."""
    try:
        return _decode(packed)
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError, OverflowError,
            lzma.LZMAError) as err:
        raise ValueError(f"corrupted version-{VERSION} trajectory data ({type(err).__name__}: {err})") from err


def _decode(packed: dict) -> dict:
    e, t = packed["batch_size"]
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (e, t)):
        raise ValueError(f"batch_size must be two non-negative integers, got {packed['batch_size']!r}")
    payload = lzma.decompress(packed["payload"].numpy().tobytes())
    meta = json.loads(lzma.decompress(packed["meta_json"].numpy().tobytes()))
    fields = packed["fields"]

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
                else:
                    sd = store(entry["store"])
                    vals = _unshuffle(take(entry["at"], entry["n"] * sd.itemsize), sd, entry["n"])
                    if "nonzero" in entry:
                        nz = _bits(take(entry["nonzero"], -(-n // 8)), n)
                        if int(nz.sum()) != entry["n"]:
                            raise ValueError(f"{key!r}: the non-zero bitmap does not match the stored values")
                        col = np.zeros(n, sd)
                        col[nz] = vals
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
    steps = {k: out["tensors"][k] for k in packed.get("order", [s["key"] for s in fields if s["group"] == "steps"])}
    return {"format": packed.get("format"), "version": VERSION, "batch_size": [e, t], "tensors": steps,
            "episode_tensors": out["episode_tensors"], "meta": meta}
