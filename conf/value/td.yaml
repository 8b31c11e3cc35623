# TD-MPC2's target: r + gamma * min of two random target Q heads at a' ~ pi(z').
name: td
