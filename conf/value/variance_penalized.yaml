# The paper's VP target, exactly as the authors' code: r + gamma * (Q_tgt - alpha * clamp(Var, 0, max_variance)),
# Var over all online Q heads x a grid_size x grid_size (x, y) grid with wait = 1. Costly on CPU: see README (grid_size).
# Its options and their defaults (the authors' values) are the fields of losses.value_estimators.VariancePenalty:
# alpha, max_variance, grid_size, wait, actions (grid | sample), variance (joint | ensemble | actions).
defaults:
  - base_variance_penalized
  - _self_
_target_: losses.value_estimators.VariancePenalty
name: variance_penalized
