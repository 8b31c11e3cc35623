# TD-MPC2's loss: options and official defaults are the signature of losses.TDMPC2Loss (rho, the coefficients,
# policy_q avg | min, policy_loss official | fork, scale_tau, reward_key / target_reward_key: the replay keys the
# reward model and the TD target read, e.g. TISB's amplified key). Called with the world model (_partial_).
_target_: losses.TDMPC2Loss
_partial_: true
