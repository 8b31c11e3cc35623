"""TD-MPC2's networks as TensorDict modules: world model (encoder, dynamics, reward, policy prior, Q ensemble),
the MPPI planner, and their building blocks (SimNorm, NormedLinear MLPs, symlog two-hot)."""
from .ensemble import QEnsemble
from .layers import MishComposed, NormedLinear, SimNorm, mlp
from .planner import MPPIPlanner
from .policy import PolicyPrior
from .precision import PRECISIONS, autocast, resolve_precision
from .twohot import TwoHot, symexp, symlog
from .world_model import ModelConfig, WorldModel

__all__ = ["ModelConfig", "WorldModel", "MPPIPlanner", "QEnsemble", "PolicyPrior", "SimNorm", "NormedLinear",
           "MishComposed", "mlp", "TwoHot", "symlog", "symexp", "autocast", "resolve_precision", "PRECISIONS"]
