"""The ``intrinsic`` config group: intrinsic rewards as the parts they add to the env, the replay and the loss.

An intrinsic reward is an object with

* ``env_transform()``: a transform appended to the train and eval envs, or ``None``;
* ``replay_keys``: extra per-step keys the segment writer stores with each transition;
* ``replay_transform(reward_keys)``: a sample-time replay transform over the sampled reward entries, or ``None``;
* ``surprise_coef`` / ``surprise_target``: TD-MPC2's latent-surprise term (0: none).

A run builds its reward once (:func:`training.setup.make_intrinsic`) and hands that one object to the envs, the
agent, the replay buffer and the segment writer.

``conf/intrinsic/<name>.yaml`` names its class in ``_target_``; its fields are the options (and the schema,
:func:`training.configs.schema_of`). An agent checks what it is given: offline agents refuse an env transform,
agents without a latent model a surprise term.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Literal

from replay import AddIntrinsicReward, SMiRLTransform


@dataclass
class NoIntrinsic:
    """``intrinsic=none``: the task reward alone."""

    replay_keys = ()
    surprise_coef = 0.0
    surprise_target = "next"

    def env_transform(self):
        return None

    def replay_transform(self, reward_keys):
        return None


@dataclass
class SMiRL(NoIntrinsic):
    """``intrinsic=smirl``: SMiRL's density bonus (:class:`replay.SMiRLTransform`, which has the options). The env
    keeps the task reward (so TISB sees puffs only); the bonus is stored under ``("next", "smirl_bonus")`` and
    added to the sampled rewards by :class:`replay.AddIntrinsicReward` (``mode`` bonus | replace)."""

    dims: List[int] = field(default_factory=lambda: [0, 1])
    coef: float = 0.01
    mode: Literal["bonus", "replace"] = "bonus"
    std_floor: float = 0.01
    clip: float = 300.0

    replay_keys = (("next", "smirl_bonus"),)

    def env_transform(self) -> SMiRLTransform:
        return SMiRLTransform(dims=self.dims, coef=self.coef, mode="none", std_floor=self.std_floor, clip=self.clip)

    def replay_transform(self, reward_keys) -> AddIntrinsicReward:
        return AddIntrinsicReward(("next", "smirl_bonus"), reward_keys, mode=self.mode)


@dataclass
class LatentSurprise(NoIntrinsic):
    """``intrinsic=smirl_latent``: the paper's TD-MPC2 surprise, r_td = r − coef·MSE(d(z, a), sg(enc(o'))) in the TD
    target only; ``target`` next (default) | current (the quantity the authors logged)."""

    coef: float = 0.1
    target: Literal["next", "current"] = "next"

    @property
    def surprise_coef(self) -> float:
        return self.coef

    @property
    def surprise_target(self) -> str:
        return self.target
