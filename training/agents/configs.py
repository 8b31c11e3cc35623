"""Config schemas of the agents: one dataclass per ``conf/agent`` file, registered by :mod:`training.configs`.

A schema types every option of its agent (``agent.<key>``): a key it does not list or a value of the wrong type fails
when Hydra composes. The values themselves live in the YAML files (``???`` here: every agent file sets them all), so
each default is written once. A new TD-MPC2 option is a field of :class:`TDMPC2Config` (or of its ``loss`` /
``planner`` schema), a value in ``conf/agent/tdmpc2.yaml`` and a keyword of ``TDMPC2Agent`` (or of ``TDMPC2Loss`` /
``MPPIPlanner``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Union

from omegaconf import MISSING


@dataclass
class TDMPC2LossConfig:
    """``agent.loss``: the options of :class:`losses.TDMPC2Loss` (bound here, called with the world model)."""

    _target_: str = "losses.TDMPC2Loss"
    _partial_: bool = True
    rho: float = MISSING
    consistency_coef: float = MISSING
    reward_coef: float = MISSING
    value_coef: float = MISSING
    entropy_coef: float = MISSING
    policy_q: str = MISSING           # avg | min
    policy_loss: str = MISSING        # official | fork
    scale_tau: float = MISSING


@dataclass
class PlannerConfig:
    """``agent.planner``: the options of :class:`modules.MPPIPlanner` (bound here, called with the world model)."""

    _target_: str = "modules.MPPIPlanner"
    _partial_: bool = True
    mpc: bool = MISSING
    iterations: int = MISSING
    num_samples: int = MISSING
    num_elites: int = MISSING
    num_pi_trajs: int = MISSING
    min_std: float = MISSING
    max_std: float = MISSING
    temperature: float = MISSING
    plan_value: str = MISSING         # avg | min
    train_noise: float = MISSING


@dataclass
class TDMPC2Config:
    _target_: str = "training.agents.tdmpc2.TDMPC2Agent"
    name: str = "tdmpc2"
    horizon: int = MISSING
    lr: float = MISSING
    enc_lr_scale: float = MISSING
    grad_clip_norm: float = MISSING
    tau: float = MISSING
    train_mpc: bool = MISSING
    precision: str = MISSING   # fp32 | bf16 | auto (modules.precision)
    loss: TDMPC2LossConfig = field(default_factory=TDMPC2LossConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)


@dataclass
class SACConfig:
    _target_: str = "training.agents.sac.SACAgent"
    name: str = "sac"
    hidden: List[int] = MISSING
    num_qvalue_nets: int = MISSING
    lr: float = MISSING
    tau: float = MISSING
    alpha_init: float = MISSING
    target_entropy: Union[float, str] = MISSING   # "auto" = −dim(A)
    loss_function: str = MISSING
    grad_clip_norm: Optional[float] = MISSING


@dataclass
class DQNConfig:
    _target_: str = "training.agents.dqn.DQNAgent"
    name: str = "dqn"
    hidden: List[int] = MISSING
    lr: float = MISSING
    double_dqn: bool = MISSING
    loss_function: str = MISSING
    grad_clip_norm: Optional[float] = MISSING
    target_update: int = MISSING
    eps_start: float = MISSING
    eps_end: float = MISSING
    eps_fraction: float = MISSING


@dataclass
class BCConfig:
    _target_: str = "training.agents.bc.BCAgent"
    name: str = "bc"
    hidden: List[int] = MISSING
    lr: float = MISSING
    grad_clip_norm: Optional[float] = MISSING


@dataclass
class CQLConfig:
    _target_: str = "training.agents.cql.CQLAgent"
    name: str = "cql"
    hidden: List[int] = MISSING
    tau: float = MISSING
    loss_function: str = MISSING
    lr: float = MISSING
    grad_clip_norm: Optional[float] = MISSING


@dataclass
class IQLConfig:
    _target_: str = "training.agents.iql.IQLAgent"
    name: str = "iql"
    hidden: List[int] = MISSING
    lr: float = MISSING
    expectile: float = MISSING
    temperature: float = MISSING
    num_qvalue_nets: int = MISSING
    loss_function: str = MISSING
    target_update: int = MISSING
    grad_clip_norm: Optional[float] = MISSING
