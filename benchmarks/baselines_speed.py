"""Updates/s of the SAC, DQN, CQL and IQL agents at the authors' sizes, next to the same torchrl losses driven by a
minimal hand-written loop, in the same process (rounds interleaved, median of rounds).

    python benchmarks/baselines_speed.py                      # all four, 1 thread
    python benchmarks/baselines_speed.py --agents sac --rounds 5 --seconds 1

Columns:
  * update: ``agent.update(batch)`` (ours: loss, backward, clip, Adam, target update, metrics, TD error) versus
    ``loss(batch)`` → sum of ``loss_*`` → backward → clip → Adam → ``updater.step()`` on the agent's own loss
    module with a fresh Adam (minimal; fused, like the agent's), on one pre-sampled batch;
  * sample + update: the same, each with a fresh batch from its buffer — ours: :func:`replay.window_buffer` over a `WindowSampler`
    (``uniform``, windows of 1 transition, seeded); minimal: torchrl's ``TensorDictReplayBuffer`` with its default
    ``RandomSampler``, both over the same 100k rows.
The overhead is ours / minimal − 1 (the target: under 10 %).
"""
from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import time

import torch
from tensordict import TensorDict

# name: (obs dim, discrete?, batch, hidden) at the authors' sizes (docs/PAPER.md §Model-free baselines, §Offline RL)
SIZES = {
    "sac": (10, False, 256, [256, 256]),
    "dqn": (11, True, 32, [64, 64]),
    "cql": (11, True, 256, [256, 256]),
    "iql": (11, True, 256, [256, 256]),
}
NUM_CELLS, ROWS = 295, 100_000
ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _make(name: str):
    """The agent of ``conf/agent/<name>.yaml`` (built as the training app builds it) for specs of these sizes."""
    from types import SimpleNamespace

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf
    from torchrl.data import Bounded, Categorical, Composite, Unbounded

    from training.setup import make_agent, make_intrinsic

    obs_dim, discrete, batch, hidden = SIZES[name]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=[f"agent={name}", f"agent.hidden={hidden}"]),
                                     resolve=True, enum_to_str=True)
    action = Categorical(NUM_CELLS) if discrete else Bounded(torch.zeros(3), torch.ones(3), (3,))
    env = SimpleNamespace(observation_spec=Composite(observation=Unbounded((obs_dim,))), action_spec=action)
    torch.manual_seed(0)
    return make_agent(cfg, env, "cpu", make_intrinsic(cfg)), obs_dim, discrete, batch


def _data(obs_dim: int, discrete: bool, n: int) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    action = (torch.randint(NUM_CELLS, (n,), generator=g) if discrete else torch.rand(n, 3, generator=g))
    return TensorDict({"observation": torch.randn(n, obs_dim, generator=g), "action": action,
                       "episode": torch.arange(n) // 50,
                       "next": {"observation": torch.randn(n, obs_dim, generator=g),
                                "reward": -(torch.rand(n, 1, generator=g) < 0.05).float(),
                                "done": torch.zeros(n, 1, dtype=torch.bool),
                                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                                "truncated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])


def _minimal_step(loss, optim, params, clip, updater):
    def step(batch):
        out = loss(batch)
        total = sum(v for k, v in out.items() if k == "loss" or k.startswith("loss_"))
        optim.zero_grad(set_to_none=True)
        total.backward()
        if clip is not None:
            torch.nn.utils.clip_grad_norm_(params, clip)
        optim.step()
        if updater is not None:
            updater.step()
    return step


def _paired_rates(fa, fb, seconds: float) -> tuple[float, float]:
    """Calls/s of ``fa`` and ``fb`` called alternately (order flipped every pair) for ``seconds``: both see the
    same machine load, which matters on a shared 2-core machine."""
    ta = tb = 0.0
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for f in ((fa, fb) if n % 2 == 0 else (fb, fa)):
            t0 = time.perf_counter()
            f()
            dt = time.perf_counter() - t0
            if f is fa:
                ta += dt
            else:
                tb += dt
        n += 1
    return n / ta, n / tb


def measure(name: str, rounds: int, seconds: float) -> dict:
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from replay import WindowSampler, window_buffer

    agent, obs_dim, discrete, batch = _make(name)
    data = _data(obs_dim, discrete, ROWS)
    ours_rb = window_buffer(WindowSampler(1), ROWS, batch, seed=0)
    ours_rb.extend(data)
    min_rb = TensorDictReplayBuffer(storage=LazyTensorStorage(ROWS), batch_size=batch)
    min_rb.extend(data)
    params = [p for p in agent.loss.parameters() if p.requires_grad]
    minimal = _minimal_step(agent.loss, torch.optim.Adam(params, lr=3e-4, fused=True), params, agent.grad_clip_norm,
                            agent.updater)
    fixed = ours_rb.sample()
    cases = {"update_ours": lambda: agent.update(fixed.clone()), "update_min": lambda: minimal(fixed.clone()),
             "full_ours": lambda: agent.update(ours_rb.sample()), "full_min": lambda: minimal(min_rb.sample())}
    for fn in cases.values():  # warm-up
        for _ in range(3):
            fn()
    rates = {k: [] for k in cases}
    for _ in range(rounds):
        for kind in ("update", "full"):
            ours, minimal_rate = _paired_rates(cases[f"{kind}_ours"], cases[f"{kind}_min"], seconds)
            rates[f"{kind}_ours"].append(ours)
            rates[f"{kind}_min"].append(minimal_rate)
    med = {k: statistics.median(v) for k, v in rates.items()}
    return {"agent": name, "batch": batch, **med,
            "update_overhead": med["update_min"] / med["update_ours"] - 1,
            "full_overhead": med["full_min"] / med["full_ours"] - 1}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", nargs="+", default=list(SIZES), choices=list(SIZES))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=2.0, help="per case and round")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    try:
        pressure = open("/proc/pressure/cpu").read().split("\n")[0]
    except OSError:
        pressure = "n/a"
    print(f"torch threads {args.threads}; {args.rounds} rounds x {args.seconds}s per case; CPU pressure before: "
          f"{pressure}\n")
    print("| agent | batch | updates/s ours | minimal loop | overhead | sample+update/s ours | minimal loop | overhead |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.agents:
        r = measure(name, args.rounds, args.seconds)
        print(f"| {name} | {r['batch']} | {r['update_ours']:.0f} | {r['update_min']:.0f} | "
              f"{100 * r['update_overhead']:+.1f} % | {r['full_ours']:.0f} | {r['full_min']:.0f} | "
              f"{100 * r['full_overhead']:+.1f} % |", flush=True)


if __name__ == "__main__":
    main()
