# The variance penalty for the stock torchrl Q-learning losses (agent=dqn | cql): TD(0) with the next value reduced
# by alpha * clamp(Var_a Q_target(s', a), 0, max_variance). Options and defaults: the signature of
# losses.VariancePenalizedTD0Estimator (alpha 0.2, max_variance 1000); the agent binds its Q network and gamma.
_target_: losses.VariancePenalizedTD0Estimator
_partial_: true
