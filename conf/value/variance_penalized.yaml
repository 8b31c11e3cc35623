# The paper's VP target, exactly as the authors' code: r + gamma * (Q_tgt - alpha * clamp(Var, 0, 1000)),
# Var over all online Q heads x a 20x20 (x, y) grid with wait = 1. Costly on CPU: see README (grid_size).
name: variance_penalized
alpha: 0.2
max_variance: 1000.0
grid_size: 20
wait: 1.0
actions: grid             # grid | sample
variance: joint           # joint | ensemble | actions
