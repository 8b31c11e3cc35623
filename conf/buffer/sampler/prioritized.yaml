# Proportional prioritized windows (Schaul et al. 2016; pure PyTorch): replay.PrioritizedWindowSampler, whose
# signature has the options and defaults (alpha 0.6, beta 0.4 -> beta_end 1.0 over beta_steps, eps; beta_steps
# null = the run's number of updates, so beta reaches beta_end at the last update).
_target_: replay.PrioritizedWindowSampler
slice_len: ${oc.select:agent.horizon,1}
