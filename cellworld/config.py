"""Options of the BotEvade arena. Defaults reproduce the code the paper ran (cellworld_gym 0.0.139 /
cellworld_game 0.0.187–0.0.193, see docs/ENVIRONMENT.md §Fidelity); each alternative is marked as the paper's
text / the real rig or as a convenience."""
from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import asdict, dataclass, fields
from typing import Union

_CHOICES = {
    "substeps": (10, 11, "drift"),
    "speed_law": ("original", "min"),
    "snapping": ("lookup", "exact"),
    "visibility": ("exact", "cell_table", "original"),
    "predator_wander": ("uniform", "hidden_from_robot"),
    "episode_mode": ("terminate", "fixed_length"),
    "observation": ("paper10", "full11"),
    "action": ("continuous", "discrete"),
    "collisions": ("none", "pymunk"),
    "rng": ("counter", "python"),
    "invalid_action": ("raise", "clip"),
    "backend": ("auto", "torch", "c"),
}
#: bound on the magnitude of every float option: the arena computes in float32 (max ~3.4e38), and speeds, radii,
#: angles and rewards beyond this give inf and then NaN observations and returns (a real value is below 400)
MAX_MAGNITUDE = 1e6


@dataclass(frozen=True)
class BotEvadeConfig:
    """All knobs of the arena (units: arena units, seconds, env steps).

    Original code (default) vs paper text / real rig:
        substeps: 11 substeps of 0.025 s per env step (the regime of almost all of the paper's steps); 10 is the
            nominal 0.25 s; ``"drift"`` emulates the original's float clock (10 or 11, bit-exact replays).
        speed_law: ``"original"`` uses the original's ``max(d/0.2, 1)`` speed factor; ``"min"`` the probably
            intended ``min``.
        snapping: ``"lookup"`` is the original 1000×1000 nearest-free-cell table; ``"exact"`` a true nearest search.
        visibility: ``"exact"`` segment-versus-hexagon line of sight from the prey centre to the robot body
            vertices; ``"cell_table"`` the cell-to-cell visibility graph of the nearest cells; ``"original"`` the
            original's approximate visibility polygon, bit for bit (slow; for replays, see
            :mod:`cellworld.visibility_original`).
        predator_wander: ``"uniform"`` over all free cells (original code); ``"hidden_from_robot"`` only cells
            not visible from the robot (the paper's Algorithm 1).
        capture_radius / capture_requires_visibility / capture_ends_episode: a puff needs line of sight and
            a centre distance ≤ 0.1 and does not end the episode (original); the rig and paper text variants flip them.
        episode_mode: ``"terminate"`` ends the episode at the goal; ``"fixed_length"`` always runs ``max_steps``
            steps, frozen at the goal with the goal reward every step (the authors' TD-MPC2 training wrapper).
        fov_deg: prey field of view; 360 in the original (occlusion is the only limit), less gives a view cone
            (paper text / legacy environment).
        carry_controls_across_reset: the original's reset clears only the destination and path of each body; its
            last controls, pending destination and rate-limit waits carry into the next episode. ``True``
            reproduces that (needed to replay recorded traces bit for bit); the default ``False`` starts every
            episode from rest so that equal seeds give equal episodes. (``carry_cooldown_across_reset`` likewise
            for the puff cool-down of cellworld_game 0.0.187.)
        collisions: ``"none"`` (original: bodies pass through occluded cells, only the arena wall stops them) or
            ``"pymunk"`` (rigid bodies cannot enter occluded cells or leave the arena; an extension).

    Implementation (same semantics either way):
        backend: ``"auto"`` runs the fused C kernel (:mod:`cellworld.kernel`) on CPU when it supports the options
            (all but ``visibility="original"``, ``collisions="pymunk"``, ``rng="python"``, float32 and
            ``compile_engine``) and a C compiler is available, else the torch engine; ``"torch"`` always the torch
            engine; ``"c"`` the kernel or a clear error.
    """

    world: str = "21_05"
    predator: bool = True
    substeps: Union[int, str] = 11
    speed_law: str = "original"
    snapping: str = "lookup"
    visibility: str = "exact"
    predator_wander: str = "uniform"
    capture_radius: float = 0.1
    capture_requires_visibility: bool = True
    capture_ends_episode: bool = False
    cooldown_s: float = 0.5
    carry_cooldown_across_reset: bool = False
    carry_controls_across_reset: bool = False
    goal_radius: float = 0.1
    max_steps: int = 300
    episode_mode: str = "terminate"
    fov_deg: float = 360.0
    collisions: str = "none"
    observation: str = "paper10"
    action: str = "continuous"
    wait_action: bool = True
    wait_jitter: float = 0.02
    reward_puff: float = -1.0
    reward_goal: float = 1.0
    prey_speed: float = 0.5
    prey_turn_speed: float = 20.0
    predator_speed_ratio: float = 0.15
    predator_turn_ratio: float = 0.175
    rng: str = "counter"
    invalid_action: str = "raise"
    backend: str = "auto"

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _CHOICES:
                # type first: 10.0 == 10 and True == 1 would pass the membership test
                if type(value) not in (int, str) or value not in _CHOICES[f.name]:
                    raise ValueError(f"BotEvadeConfig.{f.name}={value!r} is not one of {list(_CHOICES[f.name])}")
            elif f.type == "bool" and not isinstance(value, bool):
                raise TypeError(f"BotEvadeConfig.{f.name} must be true or false, got {value!r}")
            elif f.type == "int" and (isinstance(value, bool) or not isinstance(value, numbers.Integral)):
                raise TypeError(f"BotEvadeConfig.{f.name} must be an integer, got {value!r}")
            elif f.type == "float" and (isinstance(value, bool) or not isinstance(value, numbers.Real)
                                        or not math.isfinite(value) or abs(value) > MAX_MAGNITUDE):
                raise ValueError(f"BotEvadeConfig.{f.name} must be a finite number of magnitude at most "
                                 f"{MAX_MAGNITUDE:g} (the arena's float32 arithmetic), got {value!r}")
            elif f.type == "str" and not isinstance(value, str):
                raise TypeError(f"BotEvadeConfig.{f.name} must be a string, got {value!r}")
        for name in ("capture_radius", "goal_radius", "cooldown_s", "wait_jitter", "prey_speed", "prey_turn_speed",
                     "predator_speed_ratio", "predator_turn_ratio"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"BotEvadeConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 1 <= self.max_steps < 2 ** 31:
            raise ValueError(f"BotEvadeConfig.max_steps must be in [1, 2^31), got {self.max_steps!r}")
        if not 0 < float(self.fov_deg) <= 360:
            raise ValueError(f"BotEvadeConfig.fov_deg must be in (0, 360], got {self.fov_deg!r}")

    @classmethod
    def from_kwargs(cls, **kwargs) -> "BotEvadeConfig":
        """Build from keyword arguments, rejecting unknown names with the list of valid ones."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown BotEvade option(s) {unknown}; valid options: {sorted(names)}")
        return cls(**kwargs)

    def to_dict(self) -> dict:
        return asdict(self)


def _env_schema() -> type:
    """The config schema of ``conf/env`` (the demo registers it as ``schema/env/<option>``): ``_target_`` =
    :class:`BotEvadeEnv` and the fields, types and defaults of :class:`BotEvadeConfig` (mutable, so that Hydra can
    merge into it)."""
    hints = typing.get_type_hints(BotEvadeConfig)
    schema = dataclasses.make_dataclass("BotEvadeEnvConfig", [("_target_", str, "cellworld.BotEvadeEnv")] + [
        (f.name, hints[f.name], f.default) for f in fields(BotEvadeConfig)])
    schema.__module__ = __name__
    return schema


BotEvadeEnvConfig = _env_schema()
