# BotEvade as the code the paper ran (cellworld_gym 0.0.139 / cellworld_game 0.0.187-0.0.193).
# Every key is an option of cellworld.config.BotEvadeConfig; see docs/ENVIRONMENT.md for which is which.
_target_: cellworld.BotEvadeEnv
world: "21_05"
predator: true
substeps: 11              # 11 | 10 | drift  (original: 10/11 drifting clock, 11 in the long run)
speed_law: original       # original (max quirk) | min
snapping: lookup          # lookup (original 1000x1000 table) | exact
visibility: exact         # exact | cell_table
predator_wander: uniform  # uniform (original code) | hidden_from_robot (paper's Algorithm 1)
capture_radius: 0.1
capture_requires_visibility: true
capture_ends_episode: false
cooldown_s: 0.5
carry_cooldown_across_reset: false
carry_controls_across_reset: false
goal_radius: 0.1
max_steps: 300
episode_mode: terminate   # terminate | fixed_length (authors' TD-MPC2 training wrapper)
fov_deg: 360.0
collisions: none          # none (original) | pymunk
observation: paper10      # paper10 | full11
action: continuous        # continuous (x, y, wait) | discrete (free cells)
wait_action: true
wait_jitter: 0.02
reward_puff: -1.0
reward_goal: 1.0
prey_speed: 0.5
prey_turn_speed: 20.0
predator_speed_ratio: 0.15
predator_turn_ratio: 0.175
rng: counter              # counter (vectorised, per env) | python (replays the original's random module)
invalid_action: raise     # raise | clip
backend: auto             # auto (fused C kernel on CPU where it supports the options) | torch | c; same results
