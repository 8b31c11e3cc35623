"""``OfflineAgent``: the common ground of BC, CQL and IQL — trained from a fixed dataset of discrete cell actions
(:func:`replay.offline.build_offline_dataset`), evaluated in the arena with ``env.action=discrete``."""
from __future__ import annotations

from .base import TorchRLAgent


class OfflineAgent(TorchRLAgent):
    offline = True
    action_space = "discrete"
