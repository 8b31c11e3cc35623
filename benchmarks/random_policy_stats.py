"""Statistics of the arena under uniform random 2-D destinations (the original's recording protocol): puffs per
episode, predator-visible share and goal rate over N parallel 300-step episodes.

    python benchmarks/random_policy_stats.py                  # default options
    python benchmarks/random_policy_stats.py --options '{"visibility": "cell_table"}'
"""
import argparse
import json

import torch

from cellworld.env import BotEvadeEnv


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--envs", type=int, default=48)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--options", type=json.loads, default={})
    args = ap.parse_args()
    torch.set_num_threads(1)
    env = BotEvadeEnv(num_envs=args.envs, wait_action=False, **args.options)
    env.set_seed(args.seed)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    visible = torch.zeros(args.envs)
    for _ in range(300):
        td["action"] = torch.rand(args.envs, 2, generator=g)
        td = env.step(td)["next"]
        visible += td["predator_visible"].squeeze(-1).float()
    live = ~td["goal_reached"].squeeze(-1)
    puffs = td["puff_count"].squeeze(-1)[live].float()
    print(f"options {args.options or 'default'}: {args.envs} episodes, puffs/episode mean {puffs.mean():.1f} "
          f"(sd {puffs.std():.1f}, min {puffs.min():.0f}, max {puffs.max():.0f}), predator visible "
          f"{(visible[live] / 300).mean():.3f}, goal rate {td['goal_reached'].float().mean():.3f}")


if __name__ == "__main__":
    main()
