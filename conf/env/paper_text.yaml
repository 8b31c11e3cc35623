# The paper text / real rig variant: the predator wanders only to cells it cannot see (Algorithm 1) and every
# env step is the nominal 0.25 s. Everything else as the code the paper ran.
defaults:
  - botevade
  - _self_
predator_wander: hidden_from_robot
substeps: 10
