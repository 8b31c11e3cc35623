"""Runs in progress, packed into the repository: a compact, exact, portable state that a fresh clone continues.

A study trains in jobs after which the machine may be lost (a time-limited or preemptible partition). Its finished
runs are committed (:mod:`study.run_store`); a run still training lives only in the sweep directory, whose
``checkpoint.pt`` is ~16 MB at ``preset=regime``, 70 % of it the replay buffer. ``python -m study.reproduce
<study> --pack-inflight`` writes, for every run of the study with a checkpoint and no finished summary,
``results/<study>/inflight/<run id>/`` (the run id is the run directory's name):

* ``state.pt.xz`` (:data:`PACK`): the checkpoint with its replay buffer (the storage and the segment writer's
  partial segments) replaced by what regenerates it exactly — the training env's actions in time order, [N envs,
  T steps, action dims] — and a SHA-256 of the buffer (:func:`replay_digest`); the run's ``best.pt`` less what the
  checkpoint holds (:func:`_pack_best`: nothing of it when the best is the checkpoint, else all but the
  optimisers' moments and the target critics, which evaluating the best never reads); and its
  ``train.csv`` / ``eval.csv`` up to the checkpoint's step. Format 2 (:func:`encode`) stores every tensor's bytes
  grouped by byte plane across all tensors of its element size (the exponent bytes of all float32 arrays compress
  well once they sit together) and the target critics as the XOR of their bits with the online critics', the
  whole LZMA-compressed; every byte of every tensor is kept, so the state is exact (format 1, each float tensor
  shuffled on its own, is still read). Written through a temporary file and renamed into place.
* ``.hydra/config.yaml`` and ``.hydra/overrides.yaml``: the run's stored config, as a run directory has them (so
  :func:`analysis.study.find_runs` finds the packed run by its overrides);
* ``inflight.json`` (:data:`MANIFEST`): step, updates, sizes, the digest, the packing time — for people and
  ``--status``.

The env seed plus the actions regenerate every stored observation, reward and flag bit for bit, because the
training env is a pure function of its seed and its actions (each env's random stream is its own,
:mod:`cellworld.rng`) and the buffer is what :class:`training.segment_writer.SegmentWriter` made of its steps.
:func:`time_ordered_actions` recovers the actions' time order from the buffer alone: segments are flushed in
order of (end step, env), so walking the segments from the newest back, the next one always belongs to the env
whose unassigned history ends latest (the highest index on a tie). Packing regenerates the buffer once and
refuses (:class:`InflightError`) when it does not reproduce the checkpoint's, so what is committed restores.

``python -m study.reproduce <study>`` calls :func:`restore_study` before launching: every packed run whose
sweep directory lacks a checkpoint at least as new is written there (``checkpoint.pt`` regenerated and checked
against the digest — a mismatch refuses with a clear error and writes nothing — ``best.pt``, the CSVs, the
config), and the launch resumes it as if the job had never ended. A run that a process is training (its
``run.lock`` held) is never touched. When a finished run is stored, its packed state is deleted
(:func:`drop`), so the commit that stores a run removes its in-flight state.

Limits: online runs only (an offline run's buffer is its dataset), and a buffer that never wrapped around (the
regime's capacity is its ``total_steps``); both are refused with the reason.
"""
from __future__ import annotations

import copy
import datetime
import hashlib
import io
import json
import lzma
import os
import pathlib
import shutil
import time

import torch

from training.checkpoint import load_checkpoint, save_checkpoint

INFLIGHT = "inflight"
PACK = "state.pt.xz"
MANIFEST = "inflight.json"
FORMAT = 2
#: the pack formats :func:`decode` reads (1: each float tensor byte-plane shuffled on its own)
FORMATS = (1, 2)
CHECKPOINT, BEST, CSVS = "checkpoint.pt", "best.pt", ("train.csv", "eval.csv")
HYDRA = (pathlib.Path(".hydra") / "config.yaml", pathlib.Path(".hydra") / "overrides.yaml")
_SHUFFLED = "__inflight_shuffled__"   # format 1: the marker key of a byte-plane shuffled float tensor
_TENSOR = "__inflight_tensor__"       # format 2: the marker key of a tensor (its index in the packed planes)


class InflightError(ValueError):
    """A run that cannot be packed or restored exactly (the reason and what to do)."""


# ---------------------------------------------------------------------------------------------- the replay buffer
def _flat(tree: dict | None, prefix: str = "") -> dict[str, torch.Tensor | int]:
    """Nested dicts → {"a/b": leaf} (None: empty)."""
    out = {}
    for k, v in (tree or {}).items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v
    return out


def replay_digest(rb_state: dict, writer_state: dict) -> str:
    """SHA-256 of what the replay holds: the storage's first ``_len`` rows (rows past it are never read), every key
    with its dtype and shape, and the segment writer's partial segments, fill, next id and row count."""
    storage = rb_state["_storage"]
    n = int(storage["_len"])
    h = hashlib.sha256()
    parts = {**{f"storage/{k}": v[:n] for k, v in _flat(storage["_storage"]).items()},
             **{f"writer/{k}": v for k, v in _flat(writer_state).items()}}
    for key in sorted(parts):
        v = parts[key]
        h.update(key.encode())
        if isinstance(v, torch.Tensor):
            h.update(f"{v.dtype}{list(v.shape)}".encode())
            h.update(_bytes(v).numpy().tobytes())
        else:
            h.update(repr(v).encode())
    return h.hexdigest()


def _check_regenerable(state: dict) -> None:
    if state.get("writer") is None or state.get("env") is None:
        raise InflightError("an offline run (its replay buffer is its dataset) has no env actions to pack: copy its "
                            "checkpoint.pt instead")
    storage, rb_writer = state["rb"]["_storage"], state["rb"].get("_writer", {})
    n, written = int(storage["_len"]), int(state["writer"]["rows_written"])
    if written != n or int(rb_writer.get("_write_count", n)) != n:
        raise InflightError(f"the replay buffer wrapped around ({written} rows written, {n} kept): the overwritten "
                            "rows' actions are gone, so its env cannot be replayed; pack runs whose "
                            "buffer_capacity is at least total_steps (preset=regime's is)")


def time_ordered_actions(state: dict) -> torch.Tensor:
    """The training env's actions [N envs, T steps, *action shape] recovered from a checkpoint's replay buffer and
    segment writer (see the module docstring for why the order is unambiguous)."""
    _check_regenerable(state)
    storage, writer = state["rb"]["_storage"], state["writer"]
    n_rows = int(storage["_len"])
    rows = storage["_storage"]
    fill = writer["fill"].long()
    n_envs = fill.numel()
    step = int(state["counters"]["step"])
    if step % n_envs:
        raise InflightError(f"step {step} is not a multiple of the {n_envs} envs")
    t_end = step // n_envs
    partial = writer["buffer"]
    if partial is None:   # nothing collected yet
        raise InflightError("the checkpoint holds no collected step: nothing to pack")
    act_shape, act_dtype = tuple(partial["action"].shape[2:]), partial["action"].dtype
    actions = torch.zeros((n_envs, t_end, *act_shape), dtype=act_dtype)
    ends = [t_end - int(f) for f in fill]                 # where each env's unassigned history ends
    for e in range(n_envs):
        actions[e, ends[e]:] = partial["action"][e, :int(fill[e])]
    if n_rows:
        ids, lengths = torch.unique_consecutive(rows["episode"][:n_rows], return_counts=True)
        if not torch.equal(ids, torch.arange(ids.numel())) or ids.numel() != int(writer["next_id"]):
            raise InflightError("the replay buffer's segments are not numbered 0, 1, ... in storage order: it was not "
                                "written by this trainer's segment writer")
        stops = torch.cumsum(lengths, 0).tolist()
        for k in range(ids.numel() - 1, -1, -1):
            e = max(range(n_envs), key=lambda i: (ends[i], i))
            length = int(lengths[k])
            if ends[e] - length < 0:
                raise InflightError(f"segment {k} ({length} rows) does not fit env {e}'s history: the buffer is not "
                                    "one this run's envs wrote")
            actions[e, ends[e] - length:ends[e]] = rows["action"][stops[k] - length:stops[k]]
            ends[e] -= length
    if any(ends):
        raise InflightError(f"the replay buffer does not cover every env's history from step 0 (left: {ends})")
    return actions


def regenerate(cfg: dict, actions: torch.Tensor, run_dir) -> tuple[dict, dict, dict, dict | None]:
    """Replay the training env from its seed with ``actions`` [N, T, ...] through a fresh trainer's segment writer
    and buffer (built as :class:`training.trainer.Trainer` builds them) → (buffer state, writer state, env state,
    env transform state). The global torch RNG is left as it was."""
    from training.setup import base_env
    from training.trainer import Trainer

    rng = torch.get_rng_state()
    threads = torch.get_num_threads()
    try:
        trainer = Trainer(cfg, run_dir)
        env, writer, td = trainer.env, trainer.writer, trainer.td
        if tuple(actions.shape[:1]) != (trainer.n,):
            raise InflightError(f"packed actions for {actions.shape[0]} envs, the run has {trainer.n}")
        actions = actions.to(trainer.device)
        for t in range(actions.shape[1]):
            td.set("action", actions[:, t])
            out, td = env.step_and_maybe_reset(td)
            writer.add(out)
        env_state = base_env(env).state_dict()
        transform = env.transform.state_dict() if base_env(env) is not env else None
        return trainer.rb.state_dict(), writer.state_dict(), env_state, transform
    finally:
        torch.set_rng_state(rng)
        torch.set_num_threads(threads)


def _bytes(t: torch.Tensor) -> torch.Tensor:
    """A tensor's bytes, flat uint8 (what bit-for-bit comparisons and digests read)."""
    return t.detach().cpu().contiguous().reshape(-1).view(torch.uint8)


def same(a, b) -> bool:
    """Structures equal, tensors bit for bit (dtype, shape, bytes: NaNs and signed zeros included)."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.dtype == b.dtype
                and a.shape == b.shape and torch.equal(_bytes(a), _bytes(b)))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


# ---------------------------------------------------------------------------------------------- encoding
def _planes(tensors: list[torch.Tensor]) -> tuple[torch.Tensor, list[dict]]:
    """Every tensor's bytes in one uint8 tensor, grouped by element size and, within a group, by byte plane
    across all its tensors (every tensor's first byte, then every second byte, ...): the sign and exponent bytes
    of all float32 arrays sit together, where LZMA finds what they share. → (bytes, one index entry per tensor)."""
    groups: dict[int, list[torch.Tensor]] = {}
    index = []
    for t in tensors:
        size = t.element_size()
        offset = sum(x.numel() for x in groups.get(size, []))
        groups.setdefault(size, []).append(t.reshape(-1))
        index.append({"dtype": str(t.dtype).removeprefix("torch."), "shape": list(t.shape), "size": size,
                      "offset": offset})
    parts, starts = [], {}
    at = 0
    for size in sorted(groups, reverse=True):
        flat = torch.cat([x.view(torch.uint8).reshape(-1, size) for x in groups[size]]) if groups[size] else \
            torch.zeros(0, size, dtype=torch.uint8)
        starts[size] = at
        parts.append(flat.t().contiguous().reshape(-1))
        at += flat.numel()
    for entry in index:
        entry["start"] = starts[entry["size"]]
        entry["count"] = sum(x.numel() for x in groups[entry["size"]])
    return (torch.cat(parts) if parts else torch.zeros(0, dtype=torch.uint8)), index


def _from_planes(planes: torch.Tensor, entry: dict) -> torch.Tensor:
    size, count, n = entry["size"], entry["count"], 1
    for d in entry["shape"]:
        n *= d
    group = planes[entry["start"]:entry["start"] + size * count].reshape(size, count)
    raw = group[:, entry["offset"]:entry["offset"] + n].t().clone(memory_format=torch.contiguous_format)   # its own
    return raw.reshape(-1).view(getattr(torch, entry["dtype"])).reshape(entry["shape"])


#: the integer type whose bits a float tensor of each element size is XOR-ed in
_BITS = {8: torch.int64, 4: torch.int32, 2: torch.int16}


def _online_of(key: str, siblings: dict) -> str | None:
    """The online tensor beside a target network's tensor (``target_qs.weights.0`` → ``qs.module.net.weights.0``):
    the one sibling key that starts with the name without ``target_`` and ends with the same parameter name, of
    the same dtype and shape; None if there is not exactly one."""
    if not key.startswith("target_") or "." not in key:
        return None
    name, rest = key[len("target_"):].split(".", 1)
    t = siblings[key]
    hits = [k for k, v in siblings.items() if k != key and k.startswith(name + ".") and k.endswith("." + rest)
            and isinstance(v, torch.Tensor) and v.dtype == t.dtype and v.shape == t.shape]
    return hits[0] if len(hits) == 1 else None


def _strip(tree, put):
    """``tree`` with every tensor replaced by ``{_TENSOR: index}`` (``put`` stores it once per storage view); a
    target network's float tensor is stored as the XOR of its bits with the online tensor's beside it (an
    exponential average of it: the sign, exponent and leading mantissa bits cancel), marked ``"xor"``."""
    if isinstance(tree, torch.Tensor):
        return put(tree)
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            online = _online_of(k, tree) if isinstance(v, torch.Tensor) and v.is_floating_point() \
                and v.element_size() in _BITS else None
            if online is not None:
                bits = _BITS[v.element_size()]
                x = v.detach().cpu().contiguous().view(bits) ^ tree[online].detach().cpu().contiguous().view(bits)
                out[k] = {**put(x.view(v.dtype)), "xor": online}
            else:
                out[k] = _strip(v, put)
        return out
    if isinstance(tree, (list, tuple)):
        return type(tree)(_strip(v, put) for v in tree)
    return tree


def _dress(tree, tensors: list[torch.Tensor]):
    """:func:`_strip`'s inverse."""
    if isinstance(tree, dict) and _TENSOR in tree and set(tree) <= {_TENSOR, "xor"}:
        return tensors[tree[_TENSOR]]
    if isinstance(tree, dict):
        out = {k: _dress(v, tensors) for k, v in tree.items()}
        for k, v in tree.items():
            if isinstance(v, dict) and _TENSOR in v and "xor" in v:
                t, online = out[k], out[v["xor"]]
                bits = _BITS[t.element_size()]
                out[k] = (t.view(bits) ^ online.contiguous().view(bits)).view(t.dtype)
        return out
    if isinstance(tree, (list, tuple)):
        return type(tree)(_dress(v, tensors) for v in tree)
    return tree


def encode(payload: dict) -> bytes:
    """A plain-data payload → LZMA-compressed ``torch.save`` bytes of format 2: its structure with every tensor
    replaced by an index (a tensor viewed twice stored once), the tensors' bytes grouped by byte plane
    (:func:`_planes`) and the target critics XOR-ed with the online ones (:func:`_strip`). Every bit is kept."""
    tensors: list[torch.Tensor] = []
    memo: dict = {}

    def put(t: torch.Tensor) -> dict:
        key = (t.untyped_storage().data_ptr(), t.storage_offset(), tuple(t.shape), tuple(t.stride()), t.dtype)
        if key not in memo or key[0] == 0:
            memo[key] = len(tensors)
            tensors.append(t.detach().cpu().contiguous())
        return {_TENSOR: memo[key]}

    tree = _strip({k: v for k, v in payload.items() if k != "format"}, put)
    planes, index = _planes(tensors)
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "tree": tree, "tensors": index, "planes": planes}, buf)
    return lzma.compress(buf.getvalue(), preset=9 | lzma.PRESET_EXTREME)


def _unshuffle(tree, memo: dict):
    """A format-1 payload's tensors: each float tensor was stored alone as its byte planes (``_SHUFFLED``)."""
    if isinstance(tree, dict) and _SHUFFLED in tree:
        planes = tree[_SHUFFLED]
        if id(planes) not in memo:
            dtype = getattr(torch, tree["dtype"])
            memo[id(planes)] = planes.t().contiguous().reshape(-1).view(dtype).reshape(tree["shape"])
        return memo[id(planes)]
    if isinstance(tree, dict):
        return {k: _unshuffle(v, memo) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(_unshuffle(v, memo) for v in tree)
    return tree


def decode(data: bytes, where) -> dict:
    """:func:`encode`'s inverse, for packs of format 2 and of format 1 (each float tensor byte-plane shuffled on
    its own); read with ``weights_only=True`` (no code is unpickled)."""
    try:
        payload = torch.load(io.BytesIO(lzma.decompress(data)), weights_only=True)
    except Exception as e:  # noqa: BLE001: lzma, zip and pickle errors alike
        raise InflightError(f"{where}: not a readable packed state ({type(e).__name__}: {str(e)[:200]}): restore "
                            "the file from git, or delete the in-flight directory to retrain the run") from None
    got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
    if got not in FORMATS:
        raise InflightError(f"{where}: packed state of format {got!r}, this code reads {list(FORMATS)}")
    if got == 1:
        return _unshuffle(payload, {})
    try:
        tensors = [_from_planes(payload["planes"], entry) for entry in payload["tensors"]]
        return {"format": got, **_dress(payload["tree"], tensors)}
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError) as e:
        raise InflightError(f"{where}: a damaged packed state ({type(e).__name__}: {str(e)[:200]}): restore the "
                            "file from git, or delete the in-flight directory to retrain the run") from None


# ---------------------------------------------------------------------------------------------- one run
def in_progress(run_dir) -> bool:
    """A run directory with a checkpoint and no finished ``summary.json``."""
    from analysis.study import finished

    run_dir = pathlib.Path(run_dir)
    return (run_dir / CHECKPOINT).is_file() and not finished(run_dir)


def _csv_upto(text: str, step: int) -> str:
    """A run CSV's header and its rows logged at or before ``step`` (the rows a resume keeps)."""
    lines = text.splitlines(keepends=True)
    keep = [ln for ln in lines[1:] if ln.strip() and int(float(ln.split(",", 1)[0])) <= step]
    return "".join(lines[:1] + keep)


#: what evaluating a best checkpoint never reads, so a packed ``best.pt`` takes it from the checkpoint: the
#: optimisers' moments (top-level agent keys ending in ``optim``) and the target critics (``world_model`` entries
#: under ``target_qs.``: the planner and the rollouts use the online critics, only the TD target reads these)
UNREAD_BY_EVALUATION = ("optim", "target_qs.")


def _pack_best(best: dict, state: dict) -> dict:
    """``best.pt`` less what the checkpoint already holds: its whole agent when the best is the checkpoint's (a
    validation pass and a checkpoint at one step), else what the evaluation of the best never reads
    (:data:`UNREAD_BY_EVALUATION`; at ``preset=regime`` the moments are 1.6 of best.pt's 3.0 MB compressed and the
    target critics 0.5 MB): the restored ``best.pt`` carries the checkpoint's instead. ``from_checkpoint`` lists
    agent keys (a whole entry) and [agent key, entry key] pairs (one tensor of a state dict)."""
    agent = state["agent"]
    if same(best["agent"], agent):
        return {"file": {**best, "agent": {}}, "from_checkpoint": list(agent)}
    optim, target = UNREAD_BY_EVALUATION
    whole = [k for k in best["agent"] if k.endswith(optim) and k in agent]
    wm, kept = best["agent"].get("world_model") or {}, agent.get("world_model") or {}
    entries = [e for e in wm if e.startswith(target) and e in kept and kept[e].shape == wm[e].shape]
    file_agent = {k: v for k, v in best["agent"].items() if k not in whole}
    if entries:
        file_agent["world_model"] = {e: t for e, t in wm.items() if e not in entries}
    return {"file": {**best, "agent": file_agent}, "from_checkpoint": whole + [["world_model", e] for e in entries]}


def _unpack_best(packed: dict, state: dict) -> dict:
    agent = {k: (dict(v) if isinstance(v, dict) else v) for k, v in packed["file"]["agent"].items()}
    for k in packed["from_checkpoint"]:
        if isinstance(k, str):
            agent[k] = state["agent"][k]
        else:
            key, entry = k
            agent[key][entry] = state["agent"][key][entry]
    return {**packed["file"], "agent": agent}


def pack_run(run_dir, dest) -> dict:
    """Pack the run in ``run_dir`` (a checkpoint, not finished) into ``dest`` (replacing an older pack) after
    checking that its buffer regenerates; returns the manifest."""
    run_dir, dest = pathlib.Path(run_dir), pathlib.Path(dest)
    t0 = time.perf_counter()
    state = load_checkpoint(run_dir / CHECKPOINT, map_location="cpu")
    step = int(state["counters"]["step"])
    actions = time_ordered_actions(state)
    digest = replay_digest(state["rb"], state["writer"])
    with _scratch(dest) as scratch:
        rb, writer, env, transform = regenerate(state["config"], actions, scratch)
    if replay_digest(rb, writer) != digest or not same(env, state["env"]) or \
            not same(transform, state["env_transform"]):
        raise InflightError(f"{run_dir}: replaying the env from its seed with the stored actions does not reproduce "
                            "the checkpoint's replay buffer and env: this code's env or writer differs from the one "
                            "that trained it; copy the run directory instead")
    reduced = copy.copy(state)
    reduced["rb"] = {**state["rb"], "_storage": {k: v for k, v in state["rb"]["_storage"].items() if k != "_storage"}}
    reduced["writer"] = {k: v for k, v in state["writer"].items() if k != "buffer"}
    best = _pack_best(load_checkpoint(run_dir / BEST, map_location="cpu"), state) if (run_dir / BEST).is_file() \
        else None
    files = {name: _csv_upto((run_dir / name).read_text(), step) for name in CSVS if (run_dir / name).is_file()}
    payload = {"format": FORMAT, "run_id": run_dir.name, "step": step, "state": reduced, "actions": actions,
               "replay_sha256": digest, "best": best, "files": files}
    data = encode(payload)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    for rel in HYDRA:
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(run_dir / rel, tmp / rel)
    (tmp / PACK).write_bytes(data)
    manifest = {"format": FORMAT, "run_id": run_dir.name, "step": step,
                "updates": int(state["counters"]["updates"]), "total_steps": int(state["config"]["total_steps"]),
                "bytes": len(data),
                "checkpoint_bytes": (run_dir / CHECKPOINT).stat().st_size,
                "best_bytes": (run_dir / BEST).stat().st_size if best is not None else 0,
                "replay_rows": int(state["rb"]["_storage"]["_len"]), "replay_sha256": digest,
                "pack_sha256": hashlib.sha256(data).hexdigest(),
                "hardware_segments": state["counters"].get("hardware_segments", []),
                "packed_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "pack_s": round(time.perf_counter() - t0, 1)}
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    shutil.rmtree(dest, ignore_errors=True)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp.rename(dest)
    return manifest


class _scratch:
    """A temporary directory beside ``near`` (the trainer built for a replay mkdirs its run directory)."""

    def __init__(self, near):
        self.path = pathlib.Path(near).parent / f".{pathlib.Path(near).name}.{os.getpid()}.replay"

    def __enter__(self) -> pathlib.Path:
        shutil.rmtree(self.path, ignore_errors=True)
        return self.path

    def __exit__(self, *exc) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def packed_step(src) -> int:
    """The step of the packed run in ``src`` (its manifest)."""
    return int(json.loads((pathlib.Path(src) / MANIFEST).read_text())["step"])


def unpack_run(src, run_dir) -> int:
    """Write the packed run in ``src`` into ``run_dir``: the config, the CSVs, ``best.pt`` and — its buffer
    regenerated and checked against the packed digest (:class:`InflightError` on a mismatch, nothing written) —
    ``checkpoint.pt`` last. Returns its step."""
    src, run_dir = pathlib.Path(src), pathlib.Path(run_dir)
    payload = decode((src / PACK).read_bytes(), src / PACK)
    state = payload["state"]
    with _scratch(run_dir) as scratch:
        try:
            rb, writer, env, transform = regenerate(state["config"], payload["actions"], scratch)
        except InflightError:
            raise
        except (ValueError, RuntimeError, KeyError) as e:
            raise InflightError(f"{src}: replaying the packed actions failed ({type(e).__name__}: {str(e)[:200]}): "
                                "the pack is damaged or this code's env differs from the one that packed it; "
                                "check out the commit that packed it, or delete the in-flight directory to "
                                "retrain the run") from None
    got = replay_digest(rb, writer)
    if got != payload["replay_sha256"] or not same(env, state["env"]) or not same(transform,
                                                                                   state["env_transform"]):
        raise InflightError(f"{src}: the regenerated replay buffer does not match the packed checksum (sha256 "
                            f"{got[:16]}... against {payload['replay_sha256'][:16]}...): this code's env, writer or "
                            "buffer differs from the one that packed it; check out the commit that packed it, or "
                            "delete the in-flight directory to retrain the run")
    state = {**state, "rb": {**state["rb"], "_storage": {**state["rb"]["_storage"],
                                                         "_storage": rb["_storage"]["_storage"]}},
             "writer": {**state["writer"], "buffer": writer["buffer"]}}
    for rel in HYDRA:
        (run_dir / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / rel, run_dir / rel)
    for name, text in payload["files"].items():
        (run_dir / name).write_text(text)
    if payload["best"] is not None:
        save_checkpoint(run_dir / BEST, _unpack_best(payload["best"], state))
    else:                                       # no validation yet at the packed step: an older attempt's is stale
        (run_dir / BEST).unlink(missing_ok=True)
    save_checkpoint(run_dir / CHECKPOINT, state)
    return int(payload["step"])


def drop(inflight_root, run_id: str) -> bool:
    """Delete the packed state of ``run_id`` under ``inflight_root`` (its run finished and was stored)."""
    path = pathlib.Path(inflight_root) / run_id
    if not (path / MANIFEST).exists() and not (path / PACK).exists():
        return False
    shutil.rmtree(path)
    return True


# ---------------------------------------------------------------------------------------------- a study
def pack_study(conditions: dict[str, list[str]], seeds, sweep_dir, out) -> list[str]:
    """Pack every run of the study in progress in ``sweep_dir`` into ``<out>/inflight/<run id>/`` → one line each."""
    from analysis.study import find_runs

    lines = []
    for name, by_seed in find_runs(conditions, seeds, sweep_dir).items():
        for s, run in by_seed.items():
            if run is None or not in_progress(run):
                continue
            m = pack_run(run, pathlib.Path(out) / INFLIGHT / run.name)
            lines.append(f"  packed {name} seed {s} at step {m['step']}: {m['bytes'] / 1e6:.2f} MB "
                         f"(checkpoint {m['checkpoint_bytes'] / 1e6:.1f} MB + best.pt {m['best_bytes'] / 1e6:.1f} MB)"
                         f" -> {pathlib.Path(out) / INFLIGHT / run.name}")
    return lines


def restore_study(conditions: dict[str, list[str]], seeds, sweep_dir, out) -> list[str]:
    """Write every packed run of the study (``<out>/inflight/``) into ``sweep_dir`` where the sweep directory lacks
    it, or holds an older checkpoint of it and no process trains it → one line per packed run."""
    from analysis.study import find_runs, finished

    from training.run_dir import RunDirError, RunLock

    root = pathlib.Path(out) / INFLIGHT
    if not root.is_dir():
        return []
    packed = find_runs(conditions, seeds, root)
    local = find_runs(conditions, seeds, sweep_dir)
    lines = []
    for name, by_seed in packed.items():
        for s, src in by_seed.items():
            if src is None:
                continue
            run = local[name][s] or pathlib.Path(sweep_dir) / src.name
            step = packed_step(src)
            if finished(run):
                lines.append(f"  in-flight state of {name} seed {s} ignored: {run.name} finished")
                continue
            if (run / CHECKPOINT).is_file():
                have = int(load_checkpoint(run / CHECKPOINT, map_location="cpu")["counters"]["step"])
                if have >= step:
                    lines.append(f"  in-flight state of {name} seed {s} (step {step}) not needed: {run} has step "
                                 f"{have}")
                    continue
            try:
                with RunLock(run):
                    unpack_run(src, run)
            except RunDirError as e:
                lines.append(f"  in-flight state of {name} seed {s} not restored: {e}")
                continue
            lines.append(f"  restored {name} seed {s} at step {step} from {src} -> {run}")
    return lines
