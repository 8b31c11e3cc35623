# The loss's own TD target (the node is empty): TD-MPC2's losses.LatentTDTarget, r + gamma * min of two random target
# Q heads at a' ~ pi(z'); torchrl's TD(0) for the stock losses (DQN, CQL, SAC, IQL).
