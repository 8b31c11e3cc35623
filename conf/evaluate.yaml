# Roll out a trained agent: python -m training.evaluate run_dir=<a training run directory> [episodes=100 mpc=false]
run_dir: ???              # the training run (holds checkpoint.pt, and best.pt)
checkpoint: last          # last (checkpoint.pt) | best (best.pt: the best validation success, as the paper)
episodes: 100
num_envs: 10
mpc: true                 # plan (true) or act with the policy prior's mean (false)
seed: 777                 # eval env seed
device: cpu
num_threads: 1
episode_mode: terminate   # terminate (end at the goal) | fixed_length (as in training)
gif: true                 # GIF of the first episode
progress: true
hydra:
  run:
    dir: ${run_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}-${launch_id:}
  job:
    chdir: false
