# The paper's comparison in its regime: 100k env steps with the paper text's hyperparameters (preset=regime:
# gamma 0.995, lr 1e-4, batch 512, 1,000 seed steps, horizon 3; model=cpu, the lite planner, 0.5 updates per env
# step; 100 evaluation episodes of the best and the last checkpoint), 10 seeds per arm: VP-TD-MPC2 and each of its
# two mechanisms alone against plain TD-MPC2, and the baseline again on seeds 10-19 as the negative control.
# 50 runs, long: every finished run's light outputs are committed in results/paper_regime/runs/ as it ends
# (store: true), and the same command continues the study on any machine, training only the runs not committed:
#   python -m study.reproduce paper_regime
# Cost per run, measured by the model=cpu pilot (results/paper_regime/pilot_model_cpu/: plain TD-MPC2, eager
# updates, two runs at once on a 2-core AMD EPYC Zen 3, load 2-3.6): 8,876-8,896 s of wall-clock per 100k-step run
# (7,142-7,178 s at load 2.3: the study's seeds 0 and 1);
# VP arms cost ~2.5x a plain run (their 4 x 4 grid: updates 2.86x plain at model=cpu, benchmarks/vp_update_cost.py,
# docs/TRAINING.md): ~5 h two at once on that Zen 3, more than one 3-hour sitting; run them on a cluster.
# The competence gate (docs/ANALYSIS.md §Statistics) is paired against the straight runner on the same reported
# episodes: the baseline's success >= straight's - 0.05 with one-sided 95 % confidence, median steps <= 10 (the old
# rule, anchored on the validation episodes, is printed beside it). Success is also reported post-stratified to the
# arena's spawn distribution (arena_spawns.json, 1,000 fresh resets). A verdict on waiting, length or overlap needs
# the treatment's goal rate within 10 points of the baseline's; vp_tdmpc2's first two seeds are its pilot (below).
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
# the treatment's pilot: its first two seeds at preset=regime; until both are committed the report says
# "pilot in progress" and gives no verdict. The pilot is judged on its own seeds, the arm's verdicts on all of
# them. Whatever the pilot finds, the arm is trained at the paper's alpha (its result is the finding); after a
# failed pilot at most one arm at a calibrated penalty scale may be added, declared here before its runs start.
# vp_tdmpc2's pilot passed (goal rate -6.3 pts [-9.7, -3.0] against tdmpc2's 6 seeds then): no calibrated arm.
pilot:
  vp_tdmpc2: [0, 1]
# runs trained before summary.json recorded the hardware (ec96323): what their commit notes say (every later run
# records its own)
hardware_not_recorded:
  tdmpc2: "commit 460e1c2: a 2-core AMD EPYC Zen 3 (family 25 model 1, AVX2)"
  tisb: "commit 0ade358: a 2-core AMD EPYC Zen 3"
