# Negative rewards x200 when sampled (replay.NegativeRewardAmplifier: factor; out_key null = overwrite
# ("next","reward"), or e.g. [next, reward_amplified] with agent.loss.target_reward_key=[next, reward_amplified] to
# amplify the TD target only).
_target_: replay.NegativeRewardAmplifier
