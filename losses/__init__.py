"""Objectives and swappable TD targets: the TD-MPC2 loss (and its compiled form), the plain and the
variance-penalised targets (also as a TD(0) estimator for stock torchrl losses such as DQNLoss)."""
from .compiled_tdmpc2 import CompiledTDMPC2Loss
from .tdmpc2 import RunningScale, TDMPC2Loss
from .value_estimators import LatentTDTarget, VariancePenalizedTarget, VariancePenalizedTD0Estimator, variance_over

__all__ = ["CompiledTDMPC2Loss", "LatentTDTarget", "RunningScale", "TDMPC2Loss", "VariancePenalizedTD0Estimator",
           "VariancePenalizedTarget", "variance_over"]
