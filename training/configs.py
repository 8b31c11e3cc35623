"""Config schemas of every swappable component, registered in Hydra's ConfigStore in one place.

Each ``conf/<group>/<option>.yaml`` extends its schema through its defaults list (``- base_<option>`` then
``- _self_``), so a key the component does not take, or a value of the wrong type, fails when Hydra composes
(``buffer.options.fractoin=0.5``, ``buffer.options.fraction=abc``). Every schema carries the ``_target_`` that
:func:`training.setup` builds with ``hydra.utils.instantiate``. The schemas live beside their components:

=========  ===================================  =============================================================
group      schema                               builds
=========  ===================================  =============================================================
env        ``cellworld.config``                 ``cellworld.BotEvadeEnv`` (the fields of BotEvadeConfig)
model      :data:`ModelSchema` (ModelConfig)    ``modules.ModelConfig`` (TD-MPC2's world model sizes)
agent      :mod:`training.agents.configs`       the agent class (and TD-MPC2's ``loss`` and ``planner``)
buffer     :mod:`replay.buffers`                a ``WindowReplayBuffer`` (uniform, PER, TISB)
value      :mod:`losses.value_estimators`       the TD target (``TDTarget``, ``VariancePenalty``)
intrinsic  :mod:`training.intrinsic`            the intrinsic reward's env / replay / loss parts
logger     :mod:`training.logger`               ``RunLogger`` (CSV, optional wandb)
data       :mod:`replay.offline`                the offline dataset of agent=bc|cql|iql (``build_offline_dataset``)
=========  ===================================  =============================================================

The LLM agent's ``backend`` group is registered by its app (:mod:`llm_agent.run`, schemas beside the backends)
and the demo's ``policy`` group by :mod:`cellworld.demo` (schemas in :mod:`cellworld.policies`): this package
sits below ``llm_agent`` and composes neither.
"""
from __future__ import annotations

import dataclasses
import typing

from hydra.core.config_store import ConfigStore

from cellworld.config import BotEvadeEnvConfig
from losses.value_estimators import TDConfig, VariancePenalizedConfig
from modules.world_model import ModelConfig
from replay.buffers import PERBufferConfig, TISBBufferConfig, UniformBufferConfig
from replay.offline import OfflineDataConfig

from .agents import configs as agents
from .intrinsic import LatentSurpriseConfig, NoIntrinsicConfig, SMiRLConfig
from .logger import LoggerConfig


def schema_of(component, target: str, exclude=()) -> type:
    """A schema dataclass with ``_target_`` = ``target`` and the fields (types and defaults) of the component's own
    options dataclass ``component`` (less ``exclude``: values the run supplies), so they are written once."""
    hints = typing.get_type_hints(component)
    fields = [("_target_", str, target)] + [(f.name, hints[f.name], f.default) for f in dataclasses.fields(component)
                                            if f.name not in exclude]
    schema = dataclasses.make_dataclass(f"{component.__name__}Schema", fields)
    schema.__module__ = __name__
    return schema


EnvConfig = BotEvadeEnvConfig
ModelSchema = schema_of(ModelConfig, "modules.ModelConfig", exclude=("obs_dim", "action_dim"))

#: (group, option) → schema; ``conf/<group>/<file>.yaml`` lists ``base_<option>`` first in its defaults
SCHEMAS = {
    ("env", "botevade"): EnvConfig,
    ("model", "world_model"): ModelSchema,
    ("agent", "tdmpc2"): agents.TDMPC2Config,
    ("agent", "sac"): agents.SACConfig,
    ("agent", "dqn"): agents.DQNConfig,
    ("agent", "bc"): agents.BCConfig,
    ("agent", "cql"): agents.CQLConfig,
    ("agent", "iql"): agents.IQLConfig,
    ("buffer", "uniform"): UniformBufferConfig,
    ("buffer", "per"): PERBufferConfig,
    ("buffer", "tisb"): TISBBufferConfig,
    ("value", "td"): TDConfig,
    ("value", "variance_penalized"): VariancePenalizedConfig,
    ("intrinsic", "none"): NoIntrinsicConfig,
    ("intrinsic", "smirl"): SMiRLConfig,
    ("intrinsic", "smirl_latent"): LatentSurpriseConfig,
    ("logger", "logger"): LoggerConfig,
    ("data", "mice"): OfflineDataConfig,
}


def register_configs(schemas: dict | None = None) -> None:
    """Store ``schemas`` (default :data:`SCHEMAS`) as ``<group>/base_<option>`` in Hydra's ConfigStore; a new
    component registers its own the same way (docs/EXTENDING.md)."""
    cs = ConfigStore.instance()
    for (group, option), node in (SCHEMAS if schemas is None else schemas).items():
        cs.store(group=group, name=f"base_{option}", node=node)
