# Demo job: roll out a scripted or random policy in N batched arenas, write a summary, a GIF and a picture.
#   python -m cellworld.demo                      # defaults below
#   python -m cellworld.demo policy=cautious episodes=64 num_envs=16 env=paper_text
defaults:
  - optional schema/env@env: ${env}         # the schema of each choice: its class's options (cellworld.demo)
  - optional schema/policy@policy: ${policy}
  - env: botevade
  - policy: random
  - _self_

seed: 0
num_envs: 16          # arenas stepped together in one tensor program
episodes: 32          # finished episodes to collect
device: cpu
num_threads: 1
compile_engine: false # torch.compile the torch engine's model step (turns the faster C kernel off; for comparisons)
gif: true             # write episode.gif of the first episode of env 0
show_visibility: false

hydra:
  run:
    dir: outputs/demo/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/demo/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
