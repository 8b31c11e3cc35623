"""Agents of the training loop (the contract is documented in :mod:`training.agents.base`). ``conf/agent/<name>.yaml``
names the class in ``agent._target_``; the class's keywords are its options (the schema is derived from them,
:func:`training.configs.schema_of`).

=========  ==========================================  ==========  =======  ==========================
file       class                                       action      data     losses
=========  ==========================================  ==========  =======  ==========================
tdmpc2     :class:`~.tdmpc2.TDMPC2Agent`               continuous  online   ours (:mod:`losses`)
sac        :class:`~.sac.SACAgent`                     continuous  online   torchrl SACLoss
dqn        :class:`~.dqn.DQNAgent`                     discrete    online   torchrl DQNLoss (double)
bc         :class:`~.bc.BCAgent`                       discrete    offline  torchrl BCLoss
cql        :class:`~.cql.CQLAgent`                     discrete    offline  torchrl DiscreteCQLLoss
iql        :class:`~.iql.IQLAgent`                     discrete    offline  torchrl DiscreteIQLLoss
=========  ==========================================  ==========  =======  ==========================
"""
from .bc import BCAgent
from .cql import CQLAgent
from .dqn import DQNAgent
from .iql import IQLAgent
from .sac import SACAgent
from .tdmpc2 import TDMPC2Agent

__all__ = ["TDMPC2Agent", "SACAgent", "DQNAgent", "BCAgent", "CQLAgent", "IQLAgent"]
