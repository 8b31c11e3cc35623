# BotEvade as the code the paper ran (cellworld_gym 0.0.139 / cellworld_game 0.0.187-0.0.193): every option's
# default is that code's, written once in cellworld.config.BotEvadeConfig (docs/ENVIRONMENT.md says which is
# which). The choices, e.g. env.<option>=<value>:
#   substeps 11 | 10 | drift (original: 10/11 drifting clock, 11 in the long run); speed_law original (max quirk) | min;
#   snapping lookup (original 1000x1000 table) | exact; visibility exact | cell_table;
#   predator_wander uniform (original code) | hidden_from_robot (paper's Algorithm 1);
#   episode_mode terminate | fixed_length (authors' TD-MPC2 training wrapper); collisions none (original) | pymunk;
#   observation paper10 | full11; action continuous (x, y, wait) | discrete (free cells);
#   rng counter (vectorised, per env) | python (replays the original's random module); invalid_action raise | clip;
#   backend auto (fused C kernel on CPU where it supports the options) | torch | c (same results).
_target_: cellworld.BotEvadeEnv
