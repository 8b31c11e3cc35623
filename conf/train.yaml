# Training entry point: python -m training.train [experiment=<name>] [debug=tiny] [key=value ...]
# One config group per swappable component (mirrors the packages); experiment/ holds one file per paper condition.
# Order: this file's values first, then the groups (an agent file may set training keys, e.g. agent=sac sets
# batch_size 256), then experiment/ and debug/, then the command line.
defaults:
  - base_train             # the schema of the keys below (training.configs.TrainSchema)
  - _self_
  # the schema of each group's choice: its class's signature (training.configs.register_tree, a scan of conf/)
  - optional schema/env@env: ${choice:env}
  - optional schema/agent@agent: ${choice:agent}
  - optional schema/agent/loss@agent.loss: ${choice:agent/loss}
  - optional schema/agent/planner@agent.planner: ${choice:agent/planner}
  - optional schema/model@model: ${choice:model}
  - optional schema/buffer@buffer: ${choice:buffer}
  - optional schema/buffer/sampler@buffer.sampler: ${choice:buffer/sampler}
  - optional schema/buffer/transform@buffer.transform: ${choice:buffer/transform}
  - optional schema/value@value: ${choice:value}
  - optional schema/intrinsic@intrinsic: ${choice:intrinsic}
  - optional schema/logger@logger: ${choice:logger}
  - optional schema/data@data: ${choice:data}
  - data: null             # offline datasets for agent=bc|cql|iql (their files choose data=mice)
  - env: fixed_length      # the authors' TD-MPC2 training wrapper: 300-step episodes, frozen +1 after the goal
  - agent: tdmpc2_lite    # tdmpc2 = the official 512 x 6 planner; sac | dqn (online), bc | cql | iql (offline)
  - model: small           # TD-MPC2's world model (unused by the other agents)
  - buffer: uniform
  - value: td
  - intrinsic: none
  - logger: csv
  - preset: null           # cpu | paper: the sizes of the paper's comparison (study.reproduce)
  - experiment: null
  - debug: null
  - optional debug/planner@agent.planner: ${oc.select:debug,none}_${agent}  # debug=tiny: a toy TD-MPC2 planner
  - optional preset/value@value: ${choice:preset}_${choice:value}   # a preset's VP settings (preset/value/)
  - override hydra/job_logging: stdout   # log records on the console only: no train.log (the run prints, not logs)

experiment_name: tdmpc2
seed: 0
resume: true              # an existing run directory resumes with its stored config; false: refuse to reuse one
device: cpu               # cpu | cuda | cuda:1 | auto
num_threads: 1            # torch threads; keep 1 under multirun (docs/DEPENDENCIES.md §Threads), 2 for a lone run on 2 cores
num_envs: 8               # arenas stepped together
members: 1                # M > 1: seeds seed..seed+M-1 trained in one process, the updates stacked (training.members;
                          # TD-MPC2, value=td; each a normal run directory of its seed; pays on a GPU, docs/TRAINING.md)
total_steps: 100000       # env steps (transitions summed over the envs), the paper's 100k
seed_steps: null          # random-action steps; null = max(1000, 5 * env.max_steps)
pretrain_updates: 500     # updates once the seed steps are in; null = seed_steps (the original)
utd_ratio: 0.5            # updates per env step after pretraining (the original: 1)
batch_size: 128           # windows of agent.horizon transitions (official 256, the authors' release 512)
buffer_capacity: ${total_steps}   # rows; the original's min(buffer_size, steps)
segment_len: 100          # replay segments: an env's transitions are appended when its episode ends or after this many
discount: null            # null = TD-MPC2's heuristic from env.max_steps (300 -> 0.9833)
log_every: 500            # env steps between train.csv rows
time_limit_s: null        # stop (evaluate, checkpoint) after this much training wall-clock; null = no limit
progress: true
plugins: []              # modules imported before composition, e.g. plugins=[mypkg] (docs/EXTENDING.md)

eval:                     # docs/TRAINING.md §The loop: validation passes while training, the reported evaluation at the end
  every: 2000             # env steps between validation passes (the learning curve, eval.csv; the best-checkpoint selection)
  validation_episodes: 10 # episodes per validation pass
  validation_seed: 54321  # the validation episodes (the same every pass); must differ from seed
  episodes: 20            # the reported evaluation of the last and the best checkpoint, at the end (the authors' release: 100)
  num_envs: null          # null = eval.episodes: all episodes in one batch (planning stops for envs whose episode ended)
  mpc: true               # plan at evaluation (false: policy prior mean)
  seed: 12345             # the reported episodes, the same for every run (held out from the selection)

checkpoint:
  every: 5000

hydra:
  run:
    dir: outputs/train/${experiment_name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}-${launch_id:}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${run_id:${hydra.job.override_dirname}}   # one directory per job, named by its overrides
  output_subdir: null     # the run writes .hydra/config.yaml and overrides.yaml itself, once (training.run_dir)
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [resume, progress, num_threads, members]
