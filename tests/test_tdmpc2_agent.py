"""The TD-MPC2 agent: its TensorDict modules use the documented keys and action boxes, and it reproduces the
recorded reference run (same actions and update outputs).

``tests/data/tdmpc2_reference.pt`` holds the outputs of :func:`reference_run` (actions of every acting mode and
the metrics and priorities of three updates, two agent settings) recorded before the agent's acting path and loss
were moved onto TensorDict modules; ``python tests/test_tdmpc2_agent.py`` rewrites it from the current code.
"""
from __future__ import annotations

import ast
import pathlib
import re
from functools import partial
from types import SimpleNamespace

import torch
from tensordict import TensorDict, unravel_key_list

from losses import TDMPC2Loss
from losses.value_estimators import VariancePenalizedTarget
from modules import ModelConfig, MPPIPlanner
from training.agents.base import RunContext
from training.agents.tdmpc2 import TDMPC2Agent

ROOT = pathlib.Path(__file__).resolve().parents[1]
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


def build_agent(model: dict, agent_cfg: dict, value: dict, *, seed: int, low=0.0, high=1.0,
                surprise_coef: float = 0.0) -> TDMPC2Agent:
    """The agent as ``training.setup.make_agent`` builds it, from plain option dicts and a stand-in env (specs)."""
    space = SimpleNamespace(low=torch.as_tensor(low, dtype=torch.float32).expand(3).clone(),
                            high=torch.as_tensor(high, dtype=torch.float32).expand(3).clone())
    env = SimpleNamespace(action_spec=SimpleNamespace(space=space), observation_spec={"observation": torch.zeros(10)})
    options = dict(value)
    target = None if options.pop("name") == "td" else partial(VariancePenalizedTarget, **options)
    run = RunContext(discount=0.9833, seed=seed, device=torch.device("cpu"), total_steps=1000, value=target,
                     intrinsic=SimpleNamespace(surprise_coef=surprise_coef, surprise_target="next"),
                     model=partial(ModelConfig.from_kwargs, **model))
    cfg = dict(agent_cfg)
    return TDMPC2Agent(env, run, loss=partial(TDMPC2Loss, **cfg.pop("loss")),
                       planner=partial(MPPIPlanner, **cfg.pop("planner")), **cfg)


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
    agent = build_agent(model, agent_cfg, value, seed=3, **extra)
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


def _documented_keys() -> dict[str, tuple[list, list]]:
    """module -> (in_keys, out_keys) from the table of docs/TD_MPC2.md §TensorDict keys."""
    text = (ROOT / "docs" / "TD_MPC2.md").read_text(encoding="utf-8")
    section = text.split("## TensorDict keys", 1)[1].split("\n## ", 1)[0]
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) != 4 or not cells[0].startswith("`"):
            continue
        keys = [[ast.literal_eval(k) if k.startswith("(") else k for k in re.findall(r"`([^`]+)`", c)]
                for c in cells[1:3]]
        table[cells[0].strip("`")] = (unravel_key_list(keys[0]), unravel_key_list(keys[1]))
    return table


def _agent(low=0.0, high=1.0, action_space="symmetric", value=None) -> TDMPC2Agent:
    model, agent_cfg, _, _ = SETTINGS["official"]
    return build_agent({**model, "action_space": action_space}, agent_cfg, value or {"name": "td"}, seed=0, low=low,
                       high=high)


def test_documented_keys_are_the_modules_keys():
    agent = _agent()
    wm = agent.world_model
    modules = {name: getattr(wm, name) for name in ("encoder", "dynamics", "reward", "policy", "qs", "q_value",
                                                    "action_to_env", "action_to_agent")}
    modules["planner"], modules["value_estimator"] = agent.planner, agent.loss.value_estimator
    documented = _documented_keys()
    assert documented.keys() == modules.keys()
    for name, module in modules.items():
        assert (unravel_key_list(module.in_keys), unravel_key_list(module.out_keys)) == documented[name], name


def test_modules_write_their_keys_in_their_action_boxes():
    """Run each module on a TensorDict: the documented outputs appear with their shapes, ``("tdmpc2", "action")``
    stays in the agent's box and ``action`` in the env's, and the planner adds nothing but ``action``."""
    low, high = torch.tensor([0.0, -2.0, 1.0]), torch.tensor([1.0, 2.0, 5.0])  # an env box unlike [-1, 1]
    agent = _agent(low, high)
    wm, documented = agent.world_model, _documented_keys()
    td = TensorDict(observation=torch.randn(64, 10), batch_size=[64])
    for name in ("encoder", "policy", "dynamics", "reward", "qs", "q_value", "action_to_env"):
        before = set(td.keys(True, True))
        getattr(wm, name)(td)
        assert set(td.keys(True, True)) - before <= set(documented[name][1]), name
        assert all(k in td.keys(True, True) for k in documented[name][1]), name
    z, a, env_a = td["tdmpc2", "latent"], td["tdmpc2", "action"], td["action"]
    assert z.shape == (64, 16) and td["tdmpc2", "next_latent"].shape == (64, 16)
    assert td["tdmpc2", "q_logits"].shape == (64, 3, 21) and td["tdmpc2", "q_value"].shape == (64, 1)
    assert (a.abs() <= 1).all() and (a.abs() > 0.05).any()                       # agent box [-1, 1]
    assert ((env_a >= low) & (env_a <= high)).all()                                 # env box
    torch.testing.assert_close(env_a, low + (a + 1) / 2 * (high - low))
    back = wm.action_to_agent(TensorDict(action=env_a, batch_size=[64]))
    torch.testing.assert_close(back["tdmpc2", "action"], a, atol=1e-5, rtol=0)
    env_td = TensorDict(observation=torch.randn(5, 10), is_init=torch.ones(5, 1, dtype=torch.bool), batch_size=[5])
    for mpc in (True, False):
        agent.train_mpc = mpc
        out = agent.act(env_td.clone())
        assert set(out.keys(True, True)) == {"observation", "is_init", "action"}
        assert ((out["action"] >= low) & (out["action"] <= high)).all()
    acts = agent.policy_actions(env_td, samples=7)
    assert acts.shape == (5, 7, 3) and ((acts >= low) & (acts <= high)).all()


def test_loss_and_value_estimator_add_only_their_documented_keys():
    agent = _agent(value={"name": "variance_penalized", "grid_size": 3})
    batch = _batch(torch.Generator().manual_seed(0))
    keys = set(batch.keys(True, True))
    agent.update(batch)
    assert set(batch.keys(True, True)) - keys == {"td_error"}                      # no model key leaks
    est = agent.loss.value_estimator
    td = batch.select(("next", "observation"), ("next", "reward"), ("next", "terminated"))
    est(td)                                                                         # encodes next observations
    assert set(td.keys(True, True)) - set(batch.keys(True, True)) == {"value_target"}
    assert td["value_target"].shape == (16, 3, 1)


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
