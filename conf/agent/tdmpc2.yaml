# TD-MPC2 (official defaults, docs/TD_MPC2.md §Defaults; the authors' fork differs where noted, §Fork).
defaults:
  - loss: tdmpc2            # agent/loss=<option>: conf/agent/loss/
  - planner: mppi           # agent/planner=lite | <option>: conf/agent/planner/
  - _self_
_target_: training.agents.tdmpc2.TDMPC2Agent
horizon: 3
lr: 3.0e-4
enc_lr_scale: 0.3
grad_clip_norm: 20.0
tau: 0.01                 # Polyak rate of the target Q heads
                          # precision: fp32 (default) | bf16 | auto: autocast of the update and the planner
                          # (modules/precision.py; pays only with bf16 matrix units; auto: bf16 on CUDA or
                          # such a CPU, fp32 elsewhere, the choice recorded in summary.json)
                          # compile: false (default) | true: the update's loss compiled whole by torch.compile
                          # (losses/compiled_tdmpc2.py; fp32 only). Ice Lake, 1 thread, model=cpu batch 64: update
                          # 1.5-1.7x faster; the first update compiles ~1.5-2 CPU-min with an empty inductor cache,
                          # ~5 s from it (TORCHINDUCTOR_CACHE_DIR), so it pays from a machine's second run
                          # (docs/BENCHMARKS.md "torch.compile"). Off by default: compiled updates differ from eager
                          # at rounding level, which compounds over a run (the committed results are eager)
train_mpc: true           # plan while collecting (false: act with the policy prior; eval follows eval.mpc)
