# The paper's VP target for TD-MPC2, exactly as the authors' code: r + gamma * (Q_tgt - alpha * clamp(Var, 0,
# max_variance)), Var over all online Q heads x a grid_size x grid_size (x, y) grid with wait = 1. Costly on CPU:
# see README (grid_size). Options and defaults (the authors' values): the signature of
# losses.VariancePenalizedTarget (alpha 0.2, max_variance, grid_size 20, wait, actions, variance, chunk_rows, dedup:
# once per distinct next latent, exact).
# The agent binds the world model and gamma (_partial_). For DQN / CQL: value=variance_penalized_q.
_target_: losses.VariancePenalizedTarget
_partial_: true
