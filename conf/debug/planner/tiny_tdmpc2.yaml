# The smoke run's planner (debug=tiny with agent=tdmpc2): a few samples and iterations.
iterations: 2
num_samples: 32
num_elites: 4
num_pi_trajs: 4
