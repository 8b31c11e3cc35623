# The authors' "5M" model (TD-MPC2 size 5): 4.94M parameters with the 10-dim observation.
_target_: modules.ModelConfig
# every size is modules.ModelConfig's default (the authors' 5M model, TD-MPC2 size 5)
