# SLURM through submitit: python -m training.train -m hydra/launcher=slurm hydra.launcher.partition=<p> ...
# One job per run; set partition/account for your cluster on the command line. device=cuda asks for one GPU per
# job (gpus_per_node: 1), any other device for none; hydra.launcher.gpus_per_node=<n> overrides it.
defaults:
  - submitit_slurm
timeout_min: 2880
cpus_per_task: 2
gpus_per_node: ${gpus_for:${device}}
tasks_per_node: 1
mem_gb: 16
nodes: 1
# A job that reaches its time limit or is preempted gets SIGUSR2 signal_delay_s before the end: it checkpoints,
# submitit requeues it and it resumes in the same run directory (up to max_num_timeout time-outs).
signal_delay_s: 120
max_num_timeout: 3
