# Behaviour report: metrics (JSON + CSV), figures (PNG + SVG) and one HTML page comparing conditions.
#   python -m analysis.analyze                                   # scripted policies + the shipped mouse episodes
#   python -m analysis.analyze 'inputs=[multirun/eval/2026-01-01_00-00-00]'   # a Hydra multirun folder
#   python -m analysis.analyze 'inputs=[runs/a.traj.pt,runs/b]' mouse.paths='[/data/mice]' out_dir=report
# Inputs: rollout files written by cellworld.trajectory (*.traj.pt) or folders searched recursively for them.
inputs: []
group_by: condition     # condition (meta["condition"]) | folder (the file's parent folder) | overrides (the job's
                        # .hydra/overrides.yaml without seed keys) | file
checkpoint: last        # a training run directory's evaluation found in a folder: last (rollouts.traj.pt, the
                        # last agent) | best (rollouts_best.traj.pt, the best checkpoint); never both
out_dir: null           # null: the Hydra run dir below

mouse:
  enabled: true
  paths: null           # Episode / Experiment JSON files or folders (.json, .json.gz); null: the shipped fixture
  condition: mice
  world: "21_05"
  clean: true           # cellworld.Episode.clean(): drop the robot's stale frame-0 samples
  predator_match: before  # before (original code's binary search) | after (the prey's rule; docs/PAPER.md §Offline RL)
  cooldown: env         # env (after the puff update) | original (before it)
  allow_missing_predator: false

reference: mice         # overlap metrics compare every condition with this one

# used only when `inputs` is empty: roll out the scripted policies of cellworld.demo
default_rollouts:
  policies: [still, random, straight, cautious]   # the controls of every study report
  danger: 0.3           # cautious: wait while the visible predator is closer than this
  seeds: [0, 1, 2]      # one unit per seed
  episodes_per_seed: 16
  num_envs: 16
  env: {}               # BotEvadeEnv options (defaults: the code the paper ran)

seed: 0                 # of the random episode subsets of the matched-N measures
title: micebench behaviour report
num_threads: 1
progress: true

hydra:
  run:
    dir: outputs/analyze/${now:%Y-%m-%d_%H-%M-%S}-${launch_id:}
  sweep:
    dir: multirun/analyze/${now:%Y-%m-%d_%H-%M-%S}-${launch_id:}
    subdir: ${hydra.job.num}
  job:
    chdir: false
