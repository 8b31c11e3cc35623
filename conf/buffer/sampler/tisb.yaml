# The Trauma-Inspired Safety Buffer's sampler: a share of windows with a puff in every batch (replay.TISBSampler:
# fraction 0.5, the paper's text; mode pool = the authors' 5B candidate pool | anchored; fill; weighting window).
_target_: replay.TISBSampler
slice_len: ${oc.select:agent.horizon,1}
