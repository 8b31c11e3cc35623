# The paper's comparison in its regime: 100k env steps with the paper text's hyperparameters (preset=regime:
# gamma 0.995, lr 1e-4, batch 512, 1,000 seed steps, horizon 3; model=regime, the lite planner, 0.5 updates per env
# step; 100 evaluation episodes of the best and the last checkpoint), 10 seeds per arm: VP-TD-MPC2 and each of its
# two mechanisms alone against plain TD-MPC2, and the baseline again on seeds 10-19 as the negative control.
# 50 runs, long: every finished run's light outputs are committed in results/paper_regime/runs/ as it ends
# (store: true), and the same command continues the study on any machine, training only the runs not committed:
#   python -m training.reproduce paper_regime
# Cost per run, measured by the pilot (results/paper_regime/pilot/: plain TD-MPC2, eager updates, three runs at once
# on a 2-core Intel Xeon Ice Lake @ 2.60 GHz, load 0.5-7.4): 5,850-6,070 s of wall-clock per 100k-step run; VP arms
# ~0.8 h more (their updates cost ~55 ms of CPU more with the 4 x 4 grid, benchmarks/vp_update_cost.py); the preset
# could compile the loss (agent.compile=true, ~2x per update) once a learning-curve check allows it (not yet).
# The pilot's verdict: at model=regime plain TD-MPC2 runs straight to the goal (goal rate 1.00, 7-11 steps) but
# succeeds without a puff in only 0.35-0.71 of episodes, so it fails the competence gate (success >= 0.70) in both
# finished seeds. Pilot a larger model (e.g. model=cpu) at these hyperparameters before spending the 50 runs.
title: "The paper's regime: TD-MPC2, VP, TISB and VP-TD-MPC2 at 100k env steps, 10 seeds"
preset: regime
store: true
seeds_per_launch: 2       # launches go 2 seeds at a time through the arms: a study stopped half-way is balanced
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
conditions:
  tdmpc2: [experiment=tdmpc2]
  vp_tdmpc2: [experiment=vp_tdmpc2]      # the paper's agent: variance penalty + TISB
  tisb: [experiment=tisb]                # TISB alone
  vp: [experiment=vp]                    # the variance penalty alone
  # the negative control: the baseline again on other seeds; its difference from tdmpc2 must not be significant
  tdmpc2_seeds10_19: {overrides: [experiment=tdmpc2], seeds: [10, 11, 12, 13, 14, 15, 16, 17, 18, 19]}
contrasts:
  - [vp_tdmpc2, tdmpc2]
  - [vp, tdmpc2]
  - [tisb, tdmpc2]
negative_control: [tdmpc2_seeds10_19, tdmpc2]
