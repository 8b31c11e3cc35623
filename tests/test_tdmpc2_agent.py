"""The TD-MPC2 agent: same actions and update outputs as the recorded reference run.

``tests/data/tdmpc2_reference.pt`` holds the outputs of :func:`reference_run` (actions of every acting mode and
the metrics and priorities of three updates, two agent settings) recorded before the agent's acting path and loss
were moved onto TensorDict modules; ``python tests/test_tdmpc2_agent.py`` rewrites it from the current code.
"""
from __future__ import annotations

import pathlib

import torch
from tensordict import TensorDict

from training.agents.tdmpc2 import TDMPC2Agent

REFERENCE = pathlib.Path(__file__).resolve().parent / "data" / "tdmpc2_reference.pt"
MODEL = dict(latent_dim=16, enc_dim=32, num_enc_layers=2, mlp_dim=32, num_q=3, dropout=0.01, simnorm_dim=8,
             num_bins=21, vmin=-10.0, vmax=10.0, activation="mish")
LOSS = dict(rho=0.5, consistency_coef=20.0, reward_coef=0.1, value_coef=0.1, entropy_coef=1e-4, policy_q="avg",
            policy_loss="official", scale_tau=0.01)
PLANNER = dict(mpc=True, iterations=2, num_samples=32, num_elites=6, num_pi_trajs=4, min_std=0.05, max_std=2.0,
               temperature=0.5, plan_value="avg", train_noise=1.0)
SETTINGS = {  # name -> (model, agent, value, agent keyword options)
    "official": ({**MODEL, "action_space": "symmetric"},
                 dict(horizon=3, lr=3e-4, enc_lr_scale=0.3, grad_clip_norm=20.0, tau=0.01, train_mpc=True,
                      loss=LOSS, planner=PLANNER),
                 {"name": "td"}, {}),
    "fork_vp": ({**MODEL, "action_space": "unit"},
                dict(horizon=3, lr=3e-4, enc_lr_scale=0.3, grad_clip_norm=20.0, tau=0.01, train_mpc=False,
                     loss={**LOSS, "policy_q": "min", "policy_loss": "fork"},
                     planner={**PLANNER, "plan_value": "min", "train_noise": 0.0}),
                {"name": "variance_penalized", "alpha": 0.2, "grid_size": 3}, {"surprise_coef": 0.5}),
}


def _obs(n: int, g: torch.Generator, init: bool) -> TensorDict:
    return TensorDict(observation=torch.randn(n, 10, generator=g), is_init=torch.full((n, 1), init), batch_size=[n])


def _batch(g: torch.Generator, b: int = 16, h: int = 3, weighted: bool = False) -> TensorDict:
    obs = torch.randn(b, h + 1, 10, generator=g)
    batch = TensorDict({
        "observation": obs[:, :-1], "action": torch.rand(b, h, 3, generator=g),
        ("next", "observation"): obs[:, 1:], ("next", "reward"): -(torch.rand(b, h, 1, generator=g) < 0.3).float(),
        ("next", "terminated"): torch.rand(b, h, 1, generator=g) < 0.1}, [b, h])
    if weighted:
        batch["priority_weight"] = torch.rand(b, 1, generator=g).expand(b, h) + 0.5
    return batch


def reference_run(name: str) -> dict[str, torch.Tensor]:
    """Acting (plan / prior, exploring / eval, warm starts) and three updates of one setting, at fixed seeds."""
    model, agent_cfg, value, extra = SETTINGS[name]
    torch.manual_seed(0)  # dropout draws from the global generator
    agent = TDMPC2Agent(10, 0.0, 1.0, model=model, agent=agent_cfg, value=value, discount=0.9833, seed=3, **extra)
    g = torch.Generator().manual_seed(11)
    out = {}
    for step in range(3):
        out[f"act{step}"] = agent.act(_obs(4, g, init=step == 0))["action"].clone()
    for mpc in (True, False):
        with agent.eval_policy(mpc=mpc) as policy:
            out[f"eval_mpc{int(mpc)}"] = policy(_obs(4, g, init=True))["action"].clone()
    out["policy_actions"] = agent.policy_actions(_obs(2, g, init=True), samples=5)
    for i in range(3):
        metrics, priority = agent.update(_batch(g, weighted=name == "fork_vp"))
        for k, v in metrics.items():
            out[f"update{i}/{k}"] = torch.tensor(v, dtype=torch.float64)
        out[f"update{i}/priority"] = priority.clone()
    out["act_after"] = agent.act(_obs(4, g, init=False))["action"].clone()
    return out


def test_actions_and_updates_equal_the_reference_run():
    reference = torch.load(REFERENCE, weights_only=True)
    for name in SETTINGS:
        got, want = reference_run(name), reference[name]
        assert got.keys() == want.keys(), name
        for k in want:
            torch.testing.assert_close(got[k], want[k], rtol=1e-5, atol=1e-6, msg=f"{name}: {k}")


if __name__ == "__main__":
    torch.set_num_threads(1)
    torch.save({name: reference_run(name) for name in SETTINGS}, REFERENCE)
    print(f"wrote {REFERENCE}")
