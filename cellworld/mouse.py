"""Real mouse episodes (the lab's cellworld Episode / Experiment JSON) → the shared trajectory format and
offline-RL transitions.

The conversion re-implements ``mouse_data_process/mice_replay_buffer_generation.py`` of the authors' release
(``docs/ANALYSIS.md`` §2 and ``docs/PAPER.md`` §Offline RL give the recipe):

1. Optionally ``clean`` the episode as the lab's ``cellworld.Episode.clean()`` does: drop the robot's stale
   frame-0 samples except the earliest (the tracker repeats frame 0 with bogus time stamps before the run).
2. Resample the prey at ticks ``t0 + k·dt`` (t0 = first prey sample, dt = 0.25 s): sample k is the first prey
   frame with time stamp ≥ the tick; stop when no frame is left. The robot sample for tick k is, by default,
   the **last robot frame at or before the tick** — what the original's binary search
   ``Trajectories.get_step_by_time_stamp`` returns (``predator_match="before"``, the earliest frame if none);
   ``predator_match="after"`` takes the first robot frame at or after the tick (the prey's rule).
   Sample 0 uses t0 itself.
3. Visibility: exact line of sight from the prey point to the robot point against the occluded cell hexagons
   (:func:`cellworld.geometry.line_of_sight`; the original used shapely polygons).
4. Puff = visible ∧ prey–robot distance ≤ 0.1 ∧ (prey time − last puff's robot time) > 0.5 s (strict, as the
   code; its first puff is always allowed). Goal: prey–goal distance < 0.1 (goal (1, 0.5)); the episode ends at
   the first such sample.
5. Prey heading = direction of motion from the previous sample (from (0, 0.5) before the first), in radians;
   robot heading = its tracked rotation in radians.
6. Action at sample k = index (0…F−1, free cells in id order) of the free cell whose centre is nearest to sample
   k + 1; the last sample has no action (-1).
7. Rewards −1 per puff, +1 at the goal (the original pickles' −100/+10, remapped as for IQL).

Observations in the env's layouts: ``paper10`` = prey x, y, heading; robot x, y, heading (0, 0, 0 while hidden);
goal distance; puffed; cool-down remaining; finished. ``full11`` adds the robot–prey distance at index 7 (1 while
hidden). Cool-down = max(0, 0.5 − (t − last puff)) evaluated after this sample's puff update (≈ 0.5 at a puff,
as the env reports it); the original script evaluated it before the update (0 at the puff step):
``cooldown="original"``.

Validation raises :class:`MouseDataError` (a ``ValueError``) naming the file and the problem: not JSON, missing
keys or fields, values that are not finite JSON numbers (``true``, strings, NaN), ``captures`` that is not a
list of numbers, no prey (or, unless ``allow_missing_predator``, no robot) samples, unknown agent names, time
stamps going backwards, coordinates outside the arena (e.g. raw rig units), and a world that does not match
(``occlusions`` of an Experiment JSON or the world in the file name). Size limits are checked before anything is
allocated: :data:`MAX_FILE_BYTES` per decompressed file, ``max_samples`` samples per episode and
``max_duration_s`` seconds per track (options of :class:`MouseOptions`), so one bad file cannot exhaust memory.
"""
from __future__ import annotations

import gzip
import json
import math
import pathlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources

import torch
from tensordict import TensorDict

from cellworld import geometry as geo
from cellworld.env import paper10_from_full11
from cellworld.trajectory import Trajectories, from_episodes
from cellworld.world import World

GOAL = (1.0, 0.5)
START_PREVIOUS = (0.0, 0.5)
AGENTS = ("prey", "predator")
#: tolerance (arena units) for tracked points just outside the arena wall
ARENA_TOLERANCE = 0.05
#: limits checked before anything is allocated: a real episode lasts minutes at ~90 Hz (a few thousand samples)
MAX_DURATION_S = 3600.0
MAX_SAMPLES = 2_000_000
MAX_FILE_BYTES = 128 * 2 ** 20
#: bytes that parsing one file and converting its samples may take, estimated before parsing (:func:`parse_cost`):
#: a real episode file costs ~14x its size by that estimate (it takes ~6x to parse, ~8x to convert), so files of
#: real episodes up to ~70 MiB load (~400,000 samples: ~35 minutes of both agents tracked at 90 Hz)
MAX_PARSE_BYTES = 2 ** 30
#: the estimate's bytes per JSON value (an empty object, 64 bytes, and its slot; a converted sample's row)
BYTES_PER_VALUE = 100

_NAME = re.compile(r"^(?P<prefix>[A-Za-z0-9]+)_(?P<date>\d{8})_(?P<time>\d{4})_(?P<subject>[^_]+)_"
                   r"(?P<world>\d+_\d+)_(?P<phase>[A-Za-z]+)(?P<iteration>\d+)"
                   r"(?:_episode_(?P<episode>\d+)|_experiment)?$")


class MouseDataError(ValueError):
    """A mouse data file is malformed or does not match the requested world."""


@dataclass(frozen=True)
class MouseOptions:
    """Conversion options (defaults: the authors' script)."""

    dt: float = 0.25
    puff_distance: float = 0.1
    puff_cooldown: float = 0.5
    goal_distance: float = 0.1
    clean: bool = True
    predator_match: str = "before"
    cooldown: str = "env"
    allow_missing_predator: bool = False
    max_duration_s: float = MAX_DURATION_S
    max_samples: int = MAX_SAMPLES

    def __post_init__(self):
        if self.predator_match not in ("before", "after"):
            raise ValueError(f"predator_match must be 'before' or 'after', got {self.predator_match!r}")
        if self.cooldown not in ("env", "original"):
            raise ValueError(f"cooldown must be 'env' or 'original', got {self.cooldown!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {self.dt}")
        if not (0 < self.max_duration_s < math.inf and self.max_samples >= 1):
            raise ValueError(f"max_duration_s and max_samples must be positive and finite, got "
                             f"{self.max_duration_s}, {self.max_samples}")


def parse_name(name: str) -> dict | None:
    """Parse ``PREFIX_YYYYMMDD_HHMM_SUBJECT_OCC1_OCC2_PHASE##[_episode_N|_experiment]`` (suffixes ``.json``,
    ``.json.gz`` allowed) into {prefix, date, time, subject, world, phase, iteration, episode}; None if it does
    not follow the pattern."""
    stem = pathlib.Path(name).name
    for suf in (".gz", ".json"):
        stem = stem.removesuffix(suf)
    m = _NAME.match(stem)
    if not m:
        return None
    d = m.groupdict()
    d["iteration"] = int(d["iteration"])
    d["episode"] = int(d["episode"]) if d["episode"] is not None else None
    return d


def fixture_paths() -> list[pathlib.Path]:
    """The real mouse episodes shipped with the package (``cellworld/data/mice/*.json.gz``)."""
    root = resources.files("cellworld") / "data" / "mice"
    return sorted(pathlib.Path(str(p)) for p in root.iterdir() if str(p).endswith((".json", ".json.gz")))


def parse_cost(data: bytes) -> int:
    """An upper bound (bytes) on the memory that parsing ``data`` as JSON and converting its samples takes: the text
    twice (bytes, then str) and :data:`BYTES_PER_VALUE` per structural character (``{ [ , :``). Every JSON value
    but the first follows one of them, and the largest Python object one value becomes (an empty object, 64 bytes,
    with its slot in its container) fits in that, so no shape of file (``[{},{},...]`` takes ~26x its size) can
    exceed it. Counted in C over the bytes already read: no parse needed."""
    return 2 * len(data) + BYTES_PER_VALUE * sum(data.count(c) for c in b"{[,:")


def read_json(path, max_bytes: int = MAX_FILE_BYTES, max_parse_bytes: int = MAX_PARSE_BYTES) -> object:
    """Read a ``.json`` or gzip-compressed ``.json.gz`` file (at most ``max_bytes`` after decompression, and at most
    ``max_parse_bytes`` of memory to parse by :func:`parse_cost`), raising :class:`MouseDataError` naming the file
    on bad content, on either limit and on running out of memory."""
    path = pathlib.Path(path)
    size = None
    try:
        data = bytearray()
        with (gzip.open(path, "rb") if path.suffix == ".gz" else open(path, "rb")) as f:
            while len(data) <= max_bytes:   # in 1 MiB pieces: read(max_bytes + 1) would allocate all of it at once
                piece = f.read(min(2 ** 20, max_bytes + 1 - len(data)))
                if not piece:
                    break
                data += piece
        size = len(data)
        if size > max_bytes:
            raise MouseDataError(f"{path}: larger than {max_bytes} bytes (decompressed); not a mouse episode file")
        cost = parse_cost(data)
        if cost > max_parse_bytes:
            raise MouseDataError(f"{path}: parsing its {size} bytes would take up to {cost / 2 ** 20:.0f} MiB of "
                                 f"memory, more than the {max_parse_bytes / 2 ** 20:.0f} MiB allowed "
                                 f"(cellworld.mouse.MAX_PARSE_BYTES; a real episode file takes ~14x its size)")
        text = data.decode("utf-8")
        del data
        return json.loads(text, parse_int=_json_int)
    except (FileNotFoundError, MouseDataError):
        raise
    except MemoryError:
        raise MouseDataError(f"{path}: out of memory parsing it ({size} bytes); lower "
                             f"cellworld.mouse.MAX_PARSE_BYTES to what this machine holds") from None
    except (json.JSONDecodeError, UnicodeDecodeError, OSError, EOFError, RecursionError, ValueError) as e:
        raise MouseDataError(f"{path}: not a valid JSON file ({type(e).__name__}: {e})") from e


def _json_int(text: str):
    """A JSON integer: an int, or (more than 18 digits, beyond any real count or stamp) a float, so that a
    400- or 5,000-digit literal neither hits Python's int-conversion limit nor escapes :func:`_number`'s check."""
    return int(text) if len(text.lstrip("-")) <= 18 else float(text)


# ---------------------------------------------------------------------------------------------- validation
def _tracks(episode: dict, where: str, opts: MouseOptions) -> dict[str, dict[str, torch.Tensor]]:
    """Validate an Episode JSON dict and split it into per-agent float64 tracks {t, x, y, rot, frame}."""
    if not isinstance(episode, dict):
        raise MouseDataError(f"{where}: an episode must be a JSON object, got {type(episode).__name__}")
    if "trajectories" not in episode:
        raise MouseDataError(f"{where}: no 'trajectories' key (keys: {sorted(episode)[:10]}); is this a cellworld "
                             "Episode JSON?")
    samples = episode["trajectories"]
    if not isinstance(samples, list):
        raise MouseDataError(f"{where}: 'trajectories' must be a list of samples")
    if len(samples) > opts.max_samples:
        raise MouseDataError(f"{where}: {len(samples)} samples, more than max_samples={opts.max_samples}")
    cols: dict[str, list[list[float]]] = {a: [] for a in AGENTS}
    for i, s in enumerate(samples):
        try:
            name = s["agent_name"]
            loc = s["location"]
            if not isinstance(loc, dict):
                raise TypeError("location must be an object {x, y}")
            row = [_number(s["time_stamp"], "time_stamp"), _number(loc["x"], "location.x"),
                   _number(loc["y"], "location.y"), _number(s.get("rotation", 0.0), "rotation"),
                   _number(s.get("frame", -1), "frame")]
        except (KeyError, TypeError, ValueError) as e:
            raise MouseDataError(f"{where}: sample {i} is malformed ({type(e).__name__}: {e}); each sample needs "
                                 "time_stamp, agent_name, location {x, y} (rotation, frame optional), all numbers "
                                 "finite") from e
        if not isinstance(name, str) or name not in cols:
            raise MouseDataError(f"{where}: sample {i} has unknown agent_name {name!r} (expected one of {AGENTS})")
        cols[name].append(row)
    if not cols["prey"]:
        raise MouseDataError(f"{where}: no 'prey' samples")
    if not cols["predator"] and not opts.allow_missing_predator:
        raise MouseDataError(f"{where}: no 'predator' samples (pass allow_missing_predator=True for episodes "
                             "without the robot)")
    tracks = {}
    for name, rows in cols.items():
        if not rows:
            continue
        a = torch.tensor(rows, dtype=torch.float64)
        tr = {k: a[:, i].contiguous() for i, k in enumerate(("t", "x", "y", "rot", "frame"))}
        if name == "predator" and opts.clean:
            tr = _clean_predator(tr)
        back = torch.nonzero(tr["t"][1:] < tr["t"][:-1]).squeeze(-1)
        if back.numel():
            j = int(back[0]) + 1
            raise MouseDataError(f"{where}: {name} time stamps are not monotonic: sample {j} of the {name} track is "
                                 f"at {float(tr['t'][j]):.6g} s after {float(tr['t'][j - 1]):.6g} s "
                                 f"({back.numel()} such places)")
        span = float(tr["t"][-1] - tr["t"][0])
        if span > opts.max_duration_s:
            raise MouseDataError(f"{where}: the {name} time stamps span {span:.6g} s, more than max_duration_s="
                                 f"{opts.max_duration_s:g} (time stamps must be seconds since the episode start)")
        xy = torch.stack([tr["x"], tr["y"]], -1)
        out = geo.distance_to_wall(xy) < -ARENA_TOLERANCE
        if bool(out.any()):
            j = int(torch.nonzero(out)[0])
            raise MouseDataError(f"{where}: {name} sample {j} at ({float(xy[j, 0]):.4g}, {float(xy[j, 1]):.4g}) lies "
                                 "outside the arena; locations must be in canonical units (arena hexagon centred at "
                                 "(0.5, 0.5), circumradius 0.5), not raw rig coordinates")
        tracks[name] = tr
    return tracks


def _number(value, field: str) -> float:
    """A finite JSON number as float (``true``, strings, null, NaN/inf and integers beyond a float are refused):
    the one conversion every number of a mouse file goes through."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{field} must be a number, got {str(value)[:40]!r}")
    try:
        out = float(value)
    except OverflowError:
        raise ValueError(f"{field} must be finite, got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(out):
        raise ValueError(f"{field} must be finite, got {value!r}")
    return out


def _captures(episode: dict, where: str) -> list:
    """The episode's ``captures`` (a list of numbers; missing or null: none)."""
    caps = episode.get("captures")
    if caps is None:
        return []
    if not isinstance(caps, list):
        raise MouseDataError(f"{where}: 'captures' must be a list, got {type(caps).__name__}")
    try:
        return [int(v) if isinstance(c, int) else v for c in caps for v in [_number(c, "captures[]")]]
    except (TypeError, ValueError) as e:
        raise MouseDataError(f"{where}: bad 'captures' entry ({e})") from e


def _clean_predator(tr: dict) -> dict:
    """``cellworld.Episode.clean``: keep the robot's frame-0 samples only at the earliest frame-0 time stamp."""
    zero = tr["frame"] == 0
    if not bool(zero.any()):
        return tr
    keep = ~zero | (tr["t"] == tr["t"][zero].min())
    return {k: v[keep] for k, v in tr.items()}


def _check_world(world: str, where: str, name_info: dict | None, declared: str | None):
    if declared is not None and str(declared) != world:
        raise MouseDataError(f"{where}: recorded in world {declared!r}, but world {world!r} was requested")
    if name_info is not None and name_info["world"] != world:
        raise MouseDataError(f"{where}: the file name says world {name_info['world']!r}, but world {world!r} was "
                             "requested")


# ---------------------------------------------------------------------------------------------- conversion
def convert_episode(episode: dict, world: World, opts: MouseOptions = MouseOptions(), where: str = "episode") -> dict:
    """One validated Episode JSON dict → a dict of per-sample tensors (L + 1 samples) for :func:`from_episodes`."""
    tracks = _tracks(episode, where, opts)
    captures = _captures(episode, where)
    prey = tracks["prey"]
    pt = prey["t"]
    # prey ticks: first frame at or after t0 + k·dt, until none is left
    # (the tick accumulates dt in floating point, as the original loop does). Stamps below 2^52·dt in magnitude
    # have a float spacing below dt, so each tick advances by more than dt/2 and the loop ends within
    # max_ticks, computed up front (the span is already bounded by max_duration_s).
    limit = 2.0 ** 52 * opts.dt
    for name, tr in tracks.items():
        worst = float(tr["t"].abs().max())
        if worst >= limit:
            raise MouseDataError(f"{where}: {name} time stamps reach {worst:.6g} s, which float64 cannot resolve at "
                                 f"the {opts.dt:g} s tick (at most {limit:.6g} s; time stamps must be seconds since "
                                 "the episode start)")
    times = pt.tolist()
    max_ticks = 2 * math.ceil((times[-1] - times[0]) / opts.dt) + 2
    idx, ticks = [0], [float(pt[0])]
    j, tick = 0, float(pt[0])
    for _ in range(max_ticks):
        tick += opts.dt
        while j < len(times) and times[j] < tick:
            j += 1
        if j == len(times):
            break
        idx.append(j)
        ticks.append(tick)
    else:
        raise MouseDataError(f"{where}: resampling did not end within {max_ticks} ticks")  # unreachable by the bound
    idx_t = torch.tensor(idx)
    tick_times = torch.tensor(ticks, dtype=torch.float64)
    prey_xy = torch.stack([prey["x"], prey["y"]], -1)[idx_t]
    prey_time = pt[idx_t]
    n = prey_xy.shape[0]
    if "predator" in tracks:
        pr = tracks["predator"]
        if opts.predator_match == "before":
            j = torch.searchsorted(pr["t"], tick_times, right=True) - 1
            j = j.clamp(0, pr["t"].numel() - 1)
        else:
            j = torch.searchsorted(pr["t"], tick_times, right=False).clamp(max=pr["t"].numel() - 1)
        pred_xy = torch.stack([pr["x"], pr["y"]], -1)[j]
        pred_rot = torch.deg2rad(pr["rot"][j])
        pred_time = pr["t"][j]
        visible = geo.line_of_sight(prey_xy, pred_xy, world.occluder_centres.to(torch.float64))
        has_pred = True
    else:
        pred_xy = torch.zeros(n, 2, dtype=torch.float64)
        pred_rot = torch.zeros(n, dtype=torch.float64)
        pred_time = prey_time
        visible = torch.zeros(n, dtype=torch.bool)
        has_pred = False
    pp = (pred_xy - prey_xy).norm(dim=-1)
    goal = torch.tensor(GOAL, dtype=torch.float64)
    goal_dist = (prey_xy - goal).norm(dim=-1)
    finished = goal_dist < opts.goal_distance
    # the episode ends at the first goal sample
    if bool(finished.any()):
        end = int(torch.nonzero(finished)[0])
        keep = slice(0, end + 1)
        prey_xy, prey_time, pred_xy, pred_rot, pred_time = (prey_xy[keep], prey_time[keep], pred_xy[keep],
                                                            pred_rot[keep], pred_time[keep])
        visible, pp, goal_dist, finished = visible[keep], pp[keep], goal_dist[keep], finished[keep]
        n = end + 1
    # puff rule with the cool-down (sequential: each puff resets the clock)
    puffed = torch.zeros(n, dtype=torch.bool)
    cooldown = torch.zeros(n, dtype=torch.float64)
    last = -opts.puff_cooldown
    vis_l, pp_l, pt_l, rt_l = visible.tolist(), pp.tolist(), prey_time.tolist(), pred_time.tolist()
    for k in range(n):
        diff = pt_l[k] - last
        p = vis_l[k] and pp_l[k] <= opts.puff_distance and diff > opts.puff_cooldown
        if p:
            puffed[k] = True
            last = rt_l[k]
        after = pt_l[k] - last
        cooldown[k] = max(0.0, opts.puff_cooldown - (diff if opts.cooldown == "original" else after))
    prev = torch.cat([torch.tensor([START_PREVIOUS], dtype=torch.float64), prey_xy[:-1]], 0)
    d = prey_xy - prev
    heading = torch.atan2(d[:, 1], d[:, 0])
    shown = torch.where(visible.unsqueeze(-1), torch.cat([pred_xy, pred_rot.unsqueeze(-1)], -1),
                        torch.zeros(n, 3, dtype=torch.float64))
    pp_obs = torch.where(visible, pp, torch.ones_like(pp))
    obs11 = torch.cat([prey_xy, heading.unsqueeze(-1), shown, goal_dist.unsqueeze(-1), pp_obs.unsqueeze(-1),
                       puffed.double().unsqueeze(-1), cooldown.unsqueeze(-1), finished.double().unsqueeze(-1)], -1)
    obs10 = paper10_from_full11(obs11)
    free_centres = world.centres[world.free_ids].to(torch.float64)
    cell = geo.nearest_centre(prey_xy, free_centres)
    action = torch.cat([cell[1:], torch.full((1,), -1, dtype=torch.long)])
    reward = -1.0 * puffed.float() + 1.0 * finished.float()
    reward[0] = 0.0
    f32 = torch.float32
    return {
        "prey_pose": torch.cat([prey_xy, heading.unsqueeze(-1)], -1).to(f32),
        "predator_pose": torch.cat([pred_xy, pred_rot.unsqueeze(-1)], -1).to(f32),
        "predator_visible": visible, "puffed": puffed, "goal_reached": finished,
        "observation": obs10.to(f32), "observation_full11": obs11.to(f32),
        "action": action, "cell": cell, "time_s": (prey_time - prey_time[0]).to(f32), "reward": reward,
        "_info": {"samples": int(n), "duration_s": float(prey_time[-1] - prey_time[0]), "has_predator": has_pred,
                  "raw_prey_samples": int(pt.numel()), "captures": captures},
    }


def _episodes_of(obj, path: pathlib.Path, world: str) -> tuple[list[tuple[dict, str, dict]], dict]:
    """Episodes [(episode dict, label, info)] of an Episode or Experiment JSON object."""
    name_info = parse_name(path.name)
    if isinstance(obj, dict) and "episodes" in obj and "trajectories" not in obj:
        _check_world(world, str(path), name_info, obj.get("occlusions"))
        eps = obj["episodes"]
        if not isinstance(eps, list):
            raise MouseDataError(f"{path}: 'episodes' must be a list")
        subject = obj.get("subject_name") or (name_info or {}).get("subject") or path.stem
        base = {"subject": subject, "experiment": obj.get("name") or path.stem, "file": path.name,
                "phase": (name_info or {}).get("phase")}
        return [(ep, f"{path}: episode {i}", dict(base, episode=i, in_experiment=True)) for i, ep in enumerate(eps)], base
    if isinstance(obj, dict) and "trajectories" in obj:
        _check_world(world, str(path), name_info, None)
        subject = (name_info or {}).get("subject") or path.stem
        base = {"subject": subject, "file": path.name, "phase": (name_info or {}).get("phase"),
                "episode": (name_info or {}).get("episode")}
        return [(obj, str(path), base)], base
    raise MouseDataError(f"{path}: neither a cellworld Episode JSON (key 'trajectories') nor an Experiment JSON "
                         f"(key 'episodes'); top-level {type(obj).__name__}"
                         f"{' with keys ' + str(sorted(obj)[:10]) if isinstance(obj, dict) else ''}")


def _expand(paths) -> list[pathlib.Path]:
    if isinstance(paths, (str, pathlib.Path)):
        paths = [paths]
    out = []
    for p in paths:
        p = pathlib.Path(p)
        if p.is_dir():
            out += sorted(q for q in p.rglob("*") if q.name.endswith((".json", ".json.gz")))
        elif p.exists():
            out.append(p)
        else:
            raise FileNotFoundError(f"mouse data path {p} does not exist")
    if not out:
        raise MouseDataError(f"no .json / .json.gz files in {list(map(str, paths))}")
    return out


def _load_file(path: pathlib.Path, w: World, world: str, opts: MouseOptions, skip_empty: bool, episodes: list,
               infos: list, skipped: list) -> None:
    """Convert the episodes of one file, appending them to ``episodes`` / ``infos`` (empty ones to ``skipped``)."""
    obj = read_json(path)
    for ep, label, info in _episodes_of(obj, path, world)[0]:
        if skip_empty and info.pop("in_experiment", False) and isinstance(ep, dict) and isinstance(
                ep.get("trajectories"), list) and not any(isinstance(s, dict) and s.get("agent_name") == "prey"
                                                          for s in ep["trajectories"]):
            skipped.append(label)
            continue
        info.pop("in_experiment", None)
        conv = convert_episode(ep, w, opts, where=label)
        extra = conv.pop("_info")
        info = dict(info, **extra, unit=str(info["subject"]))
        conv["episode_id"] = len(episodes)
        episodes.append(conv)
        infos.append(info)


def load_mouse(paths=None, world: str = "21_05", condition: str = "mice", skip_empty: bool = True,
               **options) -> Trajectories:
    """Load Episode and/or Experiment JSON files (``.json`` or ``.json.gz``; folders are searched recursively)
    into one :class:`Trajectories` (source "mouse", dt 0.25 s). ``paths=None`` loads the shipped fixture.

    Each episode's bootstrap unit is its mouse (``meta["episodes"][e]["unit"]`` = subject). Extra per-step keys:
    ``observation_full11`` [E, T, 11], ``cell`` [E, T] (free-cell index of the sample), ``time_s`` (since the
    first sample). ``action`` is the discrete cell action [E, T] int64 (-1 at the last sample and in padding).
    Experiment episodes with no prey samples are skipped (``skip_empty``) and listed in ``meta["skipped"]``.
    Options: the fields of :class:`MouseOptions`.
    """
    opts = MouseOptions(**options)
    w = World.load(world)
    files = fixture_paths() if paths is None else _expand(paths)
    episodes, infos, skipped = [], [], []
    for path in files:
        try:
            _load_file(path, w, world, opts, skip_empty, episodes, infos, skipped)
        except MemoryError:
            raise MouseDataError(f"{path}: out of memory converting its samples; lower "
                                 f"cellworld.mouse.MAX_PARSE_BYTES to what this machine holds") from None
    if not episodes:
        raise MouseDataError(f"no usable episode in {list(map(str, files))}")
    meta = {"world": world, "source": "mouse", "condition": condition, "seed": None, "dt_s": opts.dt,
            "observation_layout": "paper10", "action_space": "discrete", "max_steps": None,
            "notes": "real mouse episodes resampled to 0.25 s (cellworld.mouse)", "config": vars(opts).copy(),
            "files": [str(p.name) for p in files], "skipped": skipped, "episodes": infos}
    return from_episodes(episodes, meta)


def transitions(traj: Trajectories, layout: str = "paper10") -> TensorDict:
    """Offline-RL transitions of mouse trajectories in TorchRL's TED layout (batch [N], N = Σ L).

    Keys: ``observation`` (the ``layout`` fields: 10 ``paper10`` or 11 ``full11``; the other layout is also
    given as ``observation_full11`` / ``observation_paper10``), ``action`` (int64 cell index 0…F−1: the free cell
    of the next sample), ``action_centre`` [N, 2] (that cell's centre, for continuous methods), ``episode``,
    ``step``, and under ``"next"``: the same observations, ``reward`` [N, 1] (−1 puff, +1 goal), ``done``,
    ``terminated`` (goal reached), ``truncated`` (data ended without the goal) [N, 1].
    """
    if layout not in ("paper10", "full11"):
        raise ValueError(f"layout must be 'paper10' or 'full11', got {layout!r}")
    if "observation_full11" not in traj.steps:
        raise KeyError("transitions() needs mouse trajectories with 'observation_full11' (from load_mouse)")
    world = World.load(traj.meta.get("world", "21_05"))
    mask = traj.mask
    valid = mask[:, 1:]  # transition t → t+1 exists iff state t+1 is valid
    e_idx, t_idx = torch.nonzero(valid, as_tuple=True)
    o10, o11 = traj["observation"], traj["observation_full11"]
    first, other = (o10, o11) if layout == "paper10" else (o11, o10)
    other_key = "observation_full11" if layout == "paper10" else "observation_paper10"
    act = traj["action"][e_idx, t_idx]
    if bool((act < 0).any()):
        raise ValueError("a valid transition has no action; is this mouse data from load_mouse?")
    last = traj["done"][e_idx, t_idx + 1]
    goal = traj["goal_reached"][e_idx, t_idx + 1]
    nxt = {"observation": first[e_idx, t_idx + 1], other_key: other[e_idx, t_idx + 1],
           "reward": traj["reward"][e_idx, t_idx + 1].unsqueeze(-1),
           "done": last.unsqueeze(-1), "terminated": goal.unsqueeze(-1), "truncated": (last & ~goal).unsqueeze(-1)}
    n = e_idx.numel()
    f = torch.zeros(n, 1, dtype=torch.bool)
    return TensorDict({"observation": first[e_idx, t_idx], other_key: other[e_idx, t_idx], "action": act,
                       "action_centre": world.centres[world.free_ids[act]].to(torch.float32),
                       "episode": e_idx, "step": t_idx, "done": f, "terminated": f.clone(), "truncated": f.clone(),
                       "next": TensorDict(nxt, batch_size=[n])}, batch_size=[n])


def iter_mouse_files(paths: Iterable) -> Sequence[pathlib.Path]:
    """The ``.json`` / ``.json.gz`` files under ``paths`` (files or folders), sorted."""
    return _expand(list(paths))
