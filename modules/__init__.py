"""World model, MPPI planner and ensemble critics as TensorDict modules (the TD-MPC2 milestone; empty so far)."""
