"""One trajectory format for agent rollouts, LLM-agent rollouts and real mouse episodes.

A :class:`Trajectories` object holds E episodes padded to a common length T = (longest episode's steps) + 1 as a
TensorDict of batch shape ``[E, T]`` (``data``) plus JSON-able metadata (``meta``). Index ``t`` is the state after
``t`` steps: ``t = 0`` is the reset state, ``t = L`` (``length[e]``) the last state of episode ``e``. Entries with
``t > L`` are padding: zeros/False, with ``mask`` False. The time step is ``meta["dt_s"]`` seconds (0.25 s for
mouse data; the env's ``substeps × 0.025`` s for rollouts: 0.275 s by default, 0.25 s with ``substeps=10``).

=====================  ===================  =====================================================================
key                    shape, dtype         meaning
=====================  ===================  =====================================================================
``prey_pose``          [E, T, 3] f32        prey x, y (arena units), heading (rad); mice: direction of motion
``predator_pose``      [E, T, 3] f32        true predator x, y, heading (rad), also while hidden (zeros if none)
``predator_visible``   [E, T] bool          line of sight prey → predator at state t
``puffed``             [E, T] bool          a puff happened on the step into state t (False at t = 0)
``goal_reached``       [E, T] bool          the prey is at the goal at state t
``done``               [E, T] bool          True at t = L only (the episode ended there: goal or time limit)
``observation``        [E, T, D] f32        the policy observation at state t (D = 10 ``paper10`` or 11 ``full11``)
``action``             [E, T, A] f32 or     the action taken in state t (continuous (x, y, wait): A = 3; or a
                       [E, T] int64         discrete free-cell index); padding (zeros / -1) at t = L
``reward``             [E, T] f32           reward of the step into state t (0 at t = 0)
``mask``               [E, T] bool          t ≤ L (valid state)
``length``             [E] int64            L: number of steps (valid states = L + 1)
``episode_id``         [E] int64            index of the episode in its run, in collection order
``seed``               [E] int64            seed of the run that produced the episode (-1: none / unknown)
``env_index``          [E] int64            batch index of the env that ran it (-1 for mouse data)
=====================  ===================  =====================================================================

``meta`` (JSON-able dict): ``format`` ("micebench.trajectories"), ``version``, ``world``, ``source`` ("agent",
``"scripted"``, ``"llm"``, ``"mouse"``, ...), ``condition`` (the name a report groups by), ``seed``, ``dt_s``,
``observation_layout`` ("paper10" | "full11"), ``action_space`` ("continuous" | "discrete"), ``notes`` (free
text), ``config`` (e.g. the env options) and ``episodes``: one dict per episode (e.g. ``unit`` — the bootstrap
unit, a seed or a mouse —, ``subject``, ``file``, ``start_step``), always of length E.

On disk (:meth:`Trajectories.save` / :meth:`Trajectories.load`): one ``torch.save`` file, loadable with
``torch.load(..., weights_only=True)`` (no pickled code), in the compact version-3 form of
:mod:`cellworld.trajectory_codec` (valid states only, flags as bits, one LZMA stream; every tensor restored bit
for bit, except the ``approximate`` columns a writer names, kept on a fixed grid or as float16). Version-2 files
and version-1 files (``{"format", "version", "batch_size", "tensors": {key: tensor}, "episode_tensors", "meta"}``,
every tensor whole) still load. The suffix ``.traj.pt`` is the convention that ``python -m analysis.analyze`` looks for.

:func:`record_episodes` rolls a batched :class:`cellworld.BotEvadeEnv` and returns its episodes in this format.
"""
from __future__ import annotations

import copy
import os
import pathlib
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from cellworld import trajectory_codec

FORMAT = "micebench.trajectories"
VERSION = trajectory_codec.VERSION
SUFFIX = ".traj.pt"

#: per-step keys every trajectory set has (besides ``action``, whose shape depends on the action space)
STEP_KEYS = ("prey_pose", "predator_pose", "predator_visible", "puffed", "goal_reached", "done", "observation",
             "reward", "mask")
#: per-episode keys
EPISODE_KEYS = ("length", "episode_id", "seed", "env_index")
#: the env keys :func:`record_episodes` keeps from each state
_ENV_STATE_KEYS = ("observation", "prey_pose", "predator_pose", "predator_visible", "puffed", "goal_reached")


class Trajectories:
    """E episodes in the shared layout (see the module docstring).

    Attributes:
        steps: TensorDict of batch [E, T] with the per-step keys (``prey_pose`` ... ``mask``).
        episodes: TensorDict of batch [E] with the per-episode keys (``length``, ``episode_id``, ``seed``,
            ``env_index``).
        meta: JSON-able metadata (``meta["episodes"]``: one dict per episode).
    ``traj["key"]`` reads either.
    """

    def __init__(self, steps: TensorDictBase, episodes: TensorDictBase, meta: dict | None = None):
        if steps.batch_dims != 2:
            raise ValueError(f"step data must have batch shape [E, T], got {tuple(steps.batch_size)}")
        e = steps.batch_size[0]
        if tuple(episodes.batch_size) != (e,):
            raise ValueError(f"episode data must have batch shape [{e}], got {tuple(episodes.batch_size)}")
        missing = [k for k in STEP_KEYS + ("action",) if k not in steps]
        missing += [k for k in EPISODE_KEYS if k not in episodes]
        if missing:
            raise KeyError(f"trajectory data lacks the keys {missing}")
        meta = dict(meta or {})
        meta.setdefault("format", FORMAT)
        meta.setdefault("version", VERSION)
        eps = meta.get("episodes")
        if eps is None:
            meta["episodes"] = [{} for _ in range(e)]
        elif len(eps) != e:
            raise ValueError(f"meta['episodes'] has {len(eps)} entries for {e} episodes")
        self.steps = steps
        self.episodes = episodes
        self.meta = meta

    # ------------------------------------------------------------------ basic access
    def __len__(self) -> int:
        return self.steps.batch_size[0]

    @property
    def num_episodes(self) -> int:
        return len(self)

    @property
    def horizon(self) -> int:
        """T: padded number of states per episode."""
        return self.steps.batch_size[1]

    def __getitem__(self, key: str) -> torch.Tensor:
        if key in self.episodes:
            return self.episodes.get(key)
        return self.steps.get(key)

    @property
    def mask(self) -> torch.Tensor:
        return self.steps.get("mask")

    @property
    def length(self) -> torch.Tensor:
        return self.episodes.get("length")

    @property
    def condition(self) -> str:
        return str(self.meta.get("condition") or self.meta.get("source") or "unnamed")

    @property
    def dt_s(self) -> float:
        return float(self.meta.get("dt_s", 0.25))

    def units(self) -> list[str]:
        """Bootstrap unit of each episode: ``meta["episodes"][e]["unit"]`` if set, else the seed (or "0")."""
        seeds = self.episodes.get("seed").tolist()
        return [str(info.get("unit", max(s, 0))) for info, s in zip(self.meta["episodes"], seeds)]

    def select(self, index) -> Trajectories:
        """A new object with the episodes ``index`` (int tensor, list or slice), trimmed to their own horizon."""
        if isinstance(index, slice):
            index = torch.arange(len(self))[index]
        index = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        steps, eps = self.steps[index], self.episodes[index]
        t = int(eps.get("length").max()) + 1 if index.numel() else 1
        meta = copy.deepcopy({k: v for k, v in self.meta.items() if k != "episodes"})
        meta["episodes"] = [copy.deepcopy(self.meta["episodes"][i]) for i in index.tolist()]
        return Trajectories(steps[:, :t].clone(), eps.clone(), meta)

    def __repr__(self) -> str:
        return (f"Trajectories(condition={self.condition!r}, source={self.meta.get('source')!r}, "
                f"episodes={len(self)}, T={self.horizon}, keys={sorted(self.steps.keys())})")

    # ------------------------------------------------------------------ combining
    @staticmethod
    def cat(items: Sequence[Trajectories], meta: dict | None = None) -> Trajectories:
        """Concatenate episode sets (same step keys and shapes), padding to the longest; ``meta`` defaults to the
        first item's with ``seed`` turned into the list of distinct seeds and ``episodes`` concatenated."""
        items = list(items)
        if not items:
            raise ValueError("Trajectories.cat needs at least one item")
        keys = set(items[0].steps.keys())
        for it in items[1:]:
            if set(it.steps.keys()) != keys:
                raise ValueError(f"cannot concatenate trajectories with different keys: {sorted(keys)} vs "
                                 f"{sorted(it.steps.keys())}")
        t = max(it.horizon for it in items)
        steps = torch.cat([_pad_time(it.steps, t) for it in items], 0)
        eps = torch.cat([it.episodes for it in items], 0)
        if meta is None:
            meta = copy.deepcopy({k: v for k, v in items[0].meta.items() if k != "episodes"})
            seeds = []
            for it in items:
                s = it.meta.get("seed")
                for x in (s if isinstance(s, list) else [s]):
                    if x is not None and x not in seeds:
                        seeds.append(x)
            meta["seed"] = seeds if len(seeds) != 1 else seeds[0]
        meta = dict(meta)
        meta["episodes"] = [copy.deepcopy(info) for it in items for info in it.meta["episodes"]]
        return Trajectories(steps, eps, meta)

    # ------------------------------------------------------------------ disk
    def save(self, path, approximate: Sequence[str] | dict = ()) -> pathlib.Path:
        """Write to ``path`` in the compact form (one torch.save file, see the module docstring); parents are
        created. ``approximate``: the float columns stored approximately, key → one entry per column (e.g.
        :data:`cellworld.trajectory_codec.APPROXIMATE_ROLLOUT` for evaluation rollouts: a fixed grid), or keys
        whose every column is rounded to float16; all others bit for bit."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(trajectory_codec.encode(self.blob(), approximate), tmp)
        os.replace(tmp, path)
        return path

    def blob(self) -> dict:
        """The version-1 dict of every tensor whole (on the CPU) and the JSON-able metadata: what :meth:`save`
        encodes, and a version-1 file's content."""
        return {"format": FORMAT, "version": 1, "batch_size": list(self.steps.batch_size),
                "tensors": {k: v.detach().cpu() for k, v in self.steps.items()},
                "episode_tensors": {k: v.detach().cpu() for k, v in self.episodes.items()},
                "meta": _jsonable(self.meta)}

    @staticmethod
    def load(path) -> Trajectories:
        """Read a file written by :meth:`save` (``weights_only`` loading: no code is unpickled)."""
        path = pathlib.Path(path)
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:
            raise ValueError(f"{path}: not a readable trajectory file ({type(e).__name__}: {e})") from e
        if not isinstance(blob, dict) or blob.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file (format={blob.get('format') if isinstance(blob, dict) else type(blob).__name__!r})")
        if blob.get("version") in trajectory_codec.VERSIONS:
            try:
                blob = trajectory_codec.decode(blob)
            except (ValueError, KeyError, TypeError, IndexError) as e:
                raise ValueError(f"{path}: invalid trajectory file: {e}") from e
        _check_blob(blob, path)
        e, t = blob["batch_size"]
        steps = TensorDict(blob["tensors"], batch_size=[e, t])
        eps = TensorDict(blob["episode_tensors"], batch_size=[e])
        return Trajectories(steps, eps, blob["meta"])


#: per-step keys whose valid entries must be finite
_FINITE_KEYS = ("prey_pose", "predator_pose", "observation", "reward")


def _check_blob(blob: dict, path) -> None:
    """Validate a loaded trajectory file's types, shapes and values (before building anything from it)."""
    def bad(msg):
        raise ValueError(f"{path}: invalid trajectory file: {msg}")

    version = blob.get("version", 0)
    if isinstance(version, bool) or not isinstance(version, int) or version > VERSION:
        bad(f"format version {version!r} is not an integer <= {VERSION} (this code's)")
    size = blob.get("batch_size")
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in size)):
        bad(f"batch_size must be [E, T] of non-negative integers, got {size!r}")
    e, t = size
    for group, lead in (("tensors", (e, t)), ("episode_tensors", (e,))):
        tensors = blob.get(group)
        if not isinstance(tensors, dict):
            bad(f"{group!r} must be a dict of tensors")
        for k, v in tensors.items():
            if not isinstance(v, torch.Tensor) or tuple(v.shape[:len(lead)]) != lead:
                bad(f"{group}[{k!r}] must be a tensor with leading shape {list(lead)}, got "
                    f"{tuple(v.shape) if isinstance(v, torch.Tensor) else type(v).__name__}")
    steps, eps = blob["tensors"], blob["episode_tensors"]
    missing = [k for k in STEP_KEYS + ("action",) if k not in steps] + [k for k in EPISODE_KEYS if k not in eps]
    if missing:
        bad(f"missing keys {missing}")
    if not isinstance(blob.get("meta"), dict) or not isinstance(blob["meta"].get("episodes", []), list):
        bad("'meta' must be a dict (with 'episodes' a list)")
    length, mask = eps["length"], steps["mask"]
    if length.dtype != torch.int64 or mask.dtype != torch.bool or mask.dim() != 2:
        bad("'length' must be int64 [E] and 'mask' bool [E, T]")
    if e and (int(length.min()) < 0 or int(length.max()) >= t):
        bad(f"episode lengths must be in [0, T - 1 = {t - 1}], got {length.min().item()}..{length.max().item()}")
    if not torch.equal(mask, torch.arange(t).unsqueeze(0) <= length.unsqueeze(1)):
        bad("'mask' does not match 'length'")
    for k in ("prey_pose", "predator_pose"):
        if steps[k].dim() != 3 or steps[k].shape[-1] != 3:
            bad(f"{k!r} must be [E, T, 3], got {tuple(steps[k].shape)}")
    for k in _FINITE_KEYS:
        v = steps[k]
        if not v.dtype.is_floating_point:
            bad(f"{k!r} must be floating point, got {v.dtype}")
        if not bool(torch.isfinite(v[mask]).all()):
            e_bad = int(torch.nonzero(~torch.isfinite(v).reshape(e, t, -1).all(-1) & mask)[0, 0])
            bad(f"{k!r} has NaN or infinite values in episode {e_bad}")


def _pad_time(td: TensorDictBase, t: int) -> TensorDictBase:
    cur = td.batch_size[1]
    if cur == t:
        return td
    out = {}
    for k, v in td.items():
        pad = torch.full((v.shape[0], t - cur) + tuple(v.shape[2:]), -1 if k == "action" and not v.dtype.is_floating_point
                         else 0, dtype=v.dtype)
        out[k] = torch.cat([v, pad], 1)
    return TensorDict(out, batch_size=[td.batch_size[0], t])


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    if hasattr(x, "item"):
        return x.item()
    return str(x)


def from_episodes(episodes: Sequence[dict], meta: dict | None = None) -> Trajectories:
    """Build :class:`Trajectories` from per-episode dicts of tensors with a leading time dim of L + 1 states
    (keys as in the table, without ``mask``/``done``/padding; ``action`` may have L or L + 1 rows). Optional
    per-episode scalars: ``episode_id``, ``seed``, ``env_index``. Used by the mouse loader and tests."""
    if not episodes:
        raise ValueError("from_episodes needs at least one episode")
    lengths = [int(ep["prey_pose"].shape[0]) - 1 for ep in episodes]
    if min(lengths) < 0:
        raise ValueError("an episode has no state")
    t = max(lengths) + 1
    e = len(episodes)
    steps: dict[str, torch.Tensor] = {}
    per_step = [k for k in episodes[0] if k not in EPISODE_KEYS and isinstance(episodes[0][k], torch.Tensor)
                and episodes[0][k].dim() >= 1]
    for k in per_step:
        ref = episodes[0][k]
        fill = -1 if k == "action" and not ref.dtype.is_floating_point else 0
        buf = torch.full((e, t) + tuple(ref.shape[1:]), fill, dtype=ref.dtype)
        for i, ep in enumerate(episodes):
            v = ep[k]
            buf[i, :v.shape[0]] = v
        steps[k] = buf
    ar = torch.arange(t)
    length = torch.tensor(lengths, dtype=torch.long)
    steps["mask"] = ar.unsqueeze(0) <= length.unsqueeze(1)
    steps["done"] = ar.unsqueeze(0) == length.unsqueeze(1)
    for k in ("puffed", "goal_reached", "predator_visible"):
        steps[k] = steps[k].bool() & steps["mask"]
    eps = {"length": length,
           "episode_id": torch.tensor([int(ep.get("episode_id", i)) for i, ep in enumerate(episodes)]),
           "seed": torch.tensor([int(ep.get("seed", -1)) for ep in episodes]),
           "env_index": torch.tensor([int(ep.get("env_index", -1)) for ep in episodes])}
    return Trajectories(TensorDict(steps, batch_size=[e, t]), TensorDict(eps, batch_size=[e]), meta)


@torch.no_grad()
def record_episodes(env, policy: Callable[[TensorDictBase], TensorDictBase], num_episodes: int, *,
                    seed: int | None = None, condition: str | None = None, source: str = "agent",
                    notes: str = "", progress: bool = False, max_env_steps: int | None = None,
                    on_step: Callable | None = None, on_episode: Callable | None = None) -> Trajectories:
    """Roll the batched env with ``policy`` until ``num_episodes`` episodes are complete; return them.

    Args:
        env: a :class:`cellworld.BotEvadeEnv` (N envs). It is reset here (after ``env.set_seed(seed)`` if
            ``seed`` is given); each env is reset on its own when its episode ends (``step_and_maybe_reset``).
        policy: ``policy(td) -> td`` writing ``"action"`` ([N, 3] float or [N] int) into the TensorDict it gets.
            The td holds the env's state keys (``"observation"`` [N, D], ...), ``"is_init"`` [N, 1] bool, True
            on the first step of each env's episode (for stateful policies, e.g. to reset an MPC warm start),
            and ``"active"`` [N, 1] bool, False for envs whose current episode is not recorded (a policy may skip
            computing their action: any valid action will do). It is called under ``torch.no_grad()``.
        num_episodes: episodes to return.
        seed: seed of the env (and the ``seed`` recorded with every episode; -1 if None).
        condition, source, notes: stored in ``meta``.
        progress: show a tqdm bar over finished episodes.
        max_env_steps: optional safety cap on batched steps (raises if reached before enough episodes end).
        on_step: ``on_step(k, steps, next_td)`` after batched step ``k``, with ``steps`` the list of
            ``(env_index, episode_id, t)`` of the chosen episodes that took their step ``t`` and ``next_td`` the
            env's ``"next"`` TensorDict (to write results as they happen).
        on_episode: ``on_episode(episode)`` with each chosen episode (a one-episode :class:`Trajectories`) as soon
            as it ends, so a crash later loses none of the finished ones.

    Returned episodes are the first ``num_episodes`` episodes to **start**, ordered by (start step, env index):
    choosing them at their start (not at their end) keeps the sample unbiased: taking the first episodes to
    finish would favour short ones. Envs keep stepping until all chosen episodes have ended.
    """
    num_episodes = int(num_episodes)
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    n = env.num_envs
    if seed is not None:
        env.set_seed(int(seed))
    td = env.reset()
    roots: list[TensorDictBase] = []
    nexts: list[TensorDictBase] = []
    started: list[tuple[int, int]] = []  # (start step, env) of chosen episodes, in start order
    start_step = torch.zeros(n, dtype=torch.long)
    chosen = torch.zeros(n, dtype=torch.bool)  # the env's current episode is one of the chosen ones
    finished: dict[tuple[int, int], int] = {}  # (start step, env) -> last step index
    for i in range(min(n, num_episodes)):
        started.append((0, i))
        chosen[i] = True
    is_init = torch.ones(n, 1, dtype=torch.bool, device=env.device)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=num_episodes, desc=f"rollouts {condition or source}", unit="ep", mininterval=1.0)
    k = 0
    eid_of = list(range(min(n, num_episodes))) + [-1] * max(0, n - num_episodes)  # chosen episode of each env
    while len(finished) < num_episodes:
        if max_env_steps is not None and k >= int(max_env_steps):
            raise RuntimeError(f"record_episodes: {len(finished)}/{num_episodes} episodes after {k} batched steps")
        td.set("is_init", is_init)
        td.set("active", chosen.reshape(n, 1).to(env.device))
        td = policy(td)
        if "action" not in td:
            raise KeyError("the policy did not write 'action' into the TensorDict")
        roots.append(td.select(*_ENV_STATE_KEYS, "action").cpu())
        out, td = env.step_and_maybe_reset(td)
        nxt = out.get("next")
        nexts.append(nxt.select(*_ENV_STATE_KEYS, "reward").cpu())
        if on_step is not None:
            on_step(k, [(i, eid_of[i], k - int(start_step[i])) for i in range(n) if chosen[i]], nxt)
        done = nxt.get("done").reshape(n).cpu()
        for i in torch.nonzero(done).squeeze(-1).tolist():
            if chosen[i]:
                s0 = int(start_step[i])
                finished[(s0, i)] = k
                if on_episode is not None:
                    ep = _episode(torch.stack(roots[s0:], 0), torch.stack(nexts[s0:], 0), 0, k - s0, i,
                                  eid_of[i], seed)
                    on_episode(from_episodes([ep], _meta(env, seed, source, condition, notes, [(s0, i)])))
                if bar is not None:
                    bar.update(1)
            start_step[i] = k + 1
            chosen[i] = len(started) < num_episodes
            eid_of[i] = len(started) if chosen[i] else -1
            if chosen[i]:
                started.append((k + 1, i))
        is_init = done.reshape(n, 1).to(env.device)
        k += 1
    if bar is not None:
        bar.close()
    root_stack = torch.stack(roots, 0)  # [K, N]
    next_stack = torch.stack(nexts, 0)
    episodes = [_episode(root_stack, next_stack, s0, finished[(s0, i)], i, eid, seed)
                for eid, (s0, i) in enumerate(started)]
    return from_episodes(episodes, _meta(env, seed, source, condition, notes, started))


def _episode(root_stack, next_stack, s0: int, s1: int, i: int, eid: int, seed) -> dict:
    """Episode ``eid`` of env ``i`` over batched steps ``s0..s1`` of stacked [K, N] records, for
    :func:`from_episodes`."""
    state = {key: torch.cat([root_stack[s0, i].get(key).unsqueeze(0), next_stack[s0:s1 + 1, i].get(key)], 0)
             for key in _ENV_STATE_KEYS}
    act = root_stack[s0:s1 + 1, i].get("action")
    state["action"] = torch.cat([act, torch.zeros_like(act[:1]) - (0 if act.dtype.is_floating_point else 1)], 0)
    state["reward"] = torch.cat([torch.zeros(1), next_stack[s0:s1 + 1, i].get("reward").reshape(-1)], 0)
    for key in ("predator_visible", "puffed", "goal_reached"):
        state[key] = state[key].reshape(-1)
    state.update(episode_id=eid, seed=-1 if seed is None else int(seed), env_index=i)
    return state


def _meta(env, seed, source: str, condition, notes: str, started) -> dict:
    """The metadata of :func:`record_episodes` for the episodes ``started`` [(start step, env)]."""
    cfg = env.config
    substeps = cfg.substeps
    return {"world": cfg.world, "source": source, "condition": condition or source,
            "seed": None if seed is None else int(seed),
            "dt_s": 0.025 * substeps if isinstance(substeps, int) else 0.25,
            "observation_layout": cfg.observation,
            "action_space": cfg.action, "max_steps": int(cfg.max_steps), "notes": notes,
            "config": cfg.to_dict(), "num_envs": env.num_envs,
            "episodes": [{"unit": str(-1 if seed is None else int(seed)), "start_step": s0, "env_index": i}
                         for (s0, i) in started]}
