"""cellworld: the BotEvade predator–prey arena of the MacIver lab, faithful to the code the paper ran, as a
natively batched TorchRL environment (``BotEvadeEnv``) and a gymnasium view (``cellworld/BotEvade-v0``)."""
import gymnasium as _gymnasium

from ._name_clash import warn_if_shadowed as _warn_if_shadowed

from .config import BotEvadeConfig
from .env import BotEvadeEnv
from .world import World, list_worlds

__all__ = ["BotEvadeConfig", "BotEvadeEnv", "World", "list_worlds"]

if "cellworld/BotEvade-v0" not in _gymnasium.registry:
    _gymnasium.register(id="cellworld/BotEvade-v0", entry_point="cellworld.gym_env:BotEvadeGymEnv")

_warn_if_shadowed()
