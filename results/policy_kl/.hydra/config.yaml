reference: outputs/policy_kl/iql
agents:
- /work/sweep/outputs/reproduce/cpu/experiment=tdmpc2,preset=cpu,seed=0
- /work/sweep/outputs/reproduce/cpu/experiment=tdmpc2,preset=cpu,seed=1
- /work/sweep/outputs/reproduce/cpu/experiment=tdmpc2,preset=cpu,seed=2
- /work/sweep/outputs/reproduce/cpu/experiment=vp_tdmpc2,preset=cpu,seed=0,value.grid_size=4
- /work/sweep/outputs/reproduce/cpu/experiment=vp_tdmpc2,preset=cpu,seed=1,value.grid_size=4
- /work/sweep/outputs/reproduce/cpu/experiment=vp_tdmpc2,preset=cpu,seed=2,value.grid_size=4
states: null
samples: 64
definition: heldout
folds: 5
mix:
  lo: 1.0e-06
  hi: 1.0
  'n': 31
smoothing: 0.001
sensitivity:
- 0.01
- 0.001
- 0.0001
- 1.0e-06
seed: 0
device: cpu
num_threads: 1
