"""Scripted policies of the demo (``conf/policy/*.yaml``; each builder's signature is its node's schema).

Each builder ``f(num_envs, generator, **options)`` returns a function observation [N, 10|11] -> continuous
action [N, 3] (x, y, wait), for :func:`cellworld.demo.make_policy` (``hydra.utils.instantiate`` of the node's
``_target_``); ``generator`` is the seeded ``torch.Generator`` of the policies that draw random numbers.
"""
from __future__ import annotations

import torch

GOAL_ACTION = (1.0, 0.5, 0.0)


def random_policy(num_envs: int, generator: torch.Generator):
    """Uniform random (x, y, wait) actions; the wait dimension is drawn like x and y, so half of them wait."""
    return lambda obs: torch.rand(num_envs, 3, generator=generator)


def still_policy(num_envs: int, generator: torch.Generator):
    """Never moves: always the wait action (wait = 1; the env keeps the prey in place, ± its wait jitter). The
    control that a metric rewarding the start cell cannot tell from a mouse (``generator`` unused)."""
    wait = torch.tensor((0.0, 0.0, 1.0)).expand(num_envs, 3)
    return lambda obs: wait.clone()


def straight_policy(num_envs: int, generator: torch.Generator):
    """Always the goal cell (``generator`` unused: the policy is deterministic)."""
    goal = torch.tensor(GOAL_ACTION).expand(num_envs, 3)
    return lambda obs: goal.clone()


def cautious_policy(num_envs: int, generator: torch.Generator, danger: float = 0.3):
    """The goal cell, but wait in place while the predator is visible and closer than ``danger`` (arena units);
    ``generator`` unused (deterministic)."""
    goal = torch.tensor(GOAL_ACTION).expand(num_envs, 3)
    danger = float(danger)

    def cautious(obs):
        pred_xy, prey_xy = obs[:, 3:5], obs[:, 0:2]
        seen = pred_xy.abs().sum(-1) > 0  # predator fields are 0 while it is hidden
        close = seen & ((pred_xy - prey_xy).norm(dim=-1) < danger)
        act = goal.clone()
        act[close, 2] = 1.0  # wait
        return act
    return cautious
