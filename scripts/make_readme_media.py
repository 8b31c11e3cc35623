"""Make the README's pictures: arena.png (one frame with visibility shading) and episode.gif (the first 80 steps
of a seeded episode under uniform random destinations: the robot finds and chases the mouse).

    python scripts/make_readme_media.py                  # into outputs/scripts/ (a clone stays clean)
    python scripts/make_readme_media.py --out docs/img   # refresh the README's
"""
import argparse
import pathlib

import torch
from PIL import Image

from cellworld.env import BotEvadeEnv
from cellworld.render import write_video

OUT = pathlib.Path(__file__).resolve().parents[1] / "outputs" / "scripts"


def main(out=OUT, seed: int = 3, steps: int = 80, width: int = 420) -> None:
    torch.set_num_threads(1)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = BotEvadeEnv(num_envs=1, wait_action=False)
    env.set_seed(seed)
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    frames, trail = [env.render(0, width=width)], [td["prey_pose"][0, :2].tolist()]
    best, best_frame = -1.0, None
    for _ in range(steps):
        td["action"] = torch.rand(1, 2, generator=g)
        td = env.step(td)["next"]
        trail.append(td["prey_pose"][0, :2].tolist())
        frames.append(env.render(0, width=width, trail=trail))
        if td["done"].item():
            break
        d = (td["prey_pose"][0, :2] - td["predator_pose"][0, :2]).norm().item()
        if td["predator_visible"].item() and 0.12 < d < 0.3 and best < 0:  # a frame with the robot in view
            best = d
            best_frame = env.render(0, width=800, show_visibility=True, trail=trail)
    Image.fromarray(best_frame if best_frame is not None else env.render(0, show_visibility=True)).save(
        out / "arena.png")
    write_video(frames, out / "episode.gif", fps=6)
    print(f"wrote {out / 'arena.png'} and {out / 'episode.gif'} ({len(frames)} frames)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(OUT), help="folder of arena.png and episode.gif (docs/img: the README's)")
    main(ap.parse_args().out)
