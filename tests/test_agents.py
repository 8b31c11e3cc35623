"""The model-free (SAC, DQN) and offline (BC, CQL, IQL) agents on the shared training loop."""
from __future__ import annotations

import pathlib
import signal

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from losses import VariancePenalizedTD0Estimator
from training.agents.dqn import EpsilonGreedy
from training.evaluate import load_agent
from training.trainer import RunInterrupted, Trainer

CONF = str(pathlib.Path(__file__).resolve().parents[1] / "conf")


def _cfg(*overrides) -> dict:
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", *overrides]),
                                      resolve=True, enum_to_str=True)


@pytest.mark.parametrize("overrides", [
    ["agent=sac"], ["agent=dqn"], ["agent=dqn", "buffer=per", "value=variance_penalized_q"],
    ["agent=sac", "buffer=tisb", "intrinsic=smirl"], ["agent=dqn", "buffer=tisb"],
    ["agent=bc"], ["agent=cql"], ["agent=cql", "value=variance_penalized_q"], ["agent=iql"], ["agent=iql", "buffer=tisb"],
], ids=lambda o: " ".join(o))
def test_agent_trains_evaluates_and_writes_outputs(tmp_path, overrides):
    cfg = _cfg(*overrides)
    summary = Trainer(cfg, tmp_path).run()
    assert summary["step"] == cfg["total_steps"] and summary["updates"] > 0
    offline = cfg["agent"]["_target_"].rsplit(".", 1)[1] in ("BCAgent", "CQLAgent", "IQLAgent")
    assert summary["offline"] == offline
    assert summary["updates"] == (cfg["total_steps"] if offline else summary["updates"])
    for name in ("checkpoint.pt", "rollouts.traj.pt", "train.csv", "eval.csv", "summary.json"):
        assert (tmp_path / name).exists(), name
    rows = (tmp_path / "train.csv").read_text().splitlines()
    assert len(rows) > 1 and "nan" not in rows[-1].lower()


def test_agent_settings_follow_the_authors_scripts():
    sac = _cfg("agent=sac")
    assert (sac["batch_size"], sac["agent"]["hidden"], sac["agent"]["lr"], sac["discount"]) == (8, [256, 256], 3e-4, 0.99)
    dqn = _cfg("agent=dqn", "~debug")
    assert (dqn["batch_size"], dqn["agent"]["hidden"], dqn["agent"]["target_update"], dqn["env"]["action"]) == (
        32, [64, 64], 10000, "discrete")
    iql = _cfg("agent=iql", "~debug")
    assert (iql["agent"]["expectile"], iql["agent"]["temperature"], iql["agent"]["target_update"],
            iql["batch_size"], iql["env"]["observation"]) == (0.8, 100.0, 10, 256, "full11")


class _StopAfter(Trainer):
    """Receives SIGTERM (the flag its handler sets) after ``n`` updates."""

    n = 40

    def _update(self):
        out = super()._update()
        if self.counters["updates"] >= self.n:
            self._stop = signal.SIGTERM
        return out


@pytest.mark.parametrize("name", ["sac", "iql"])
def test_resume_equals_an_uninterrupted_run(tmp_path, name):
    straight = Trainer(_cfg(f"agent={name}"), tmp_path / "a")
    straight.run()
    with pytest.raises(RunInterrupted, match="SIGTERM"):
        _StopAfter(_cfg(f"agent={name}"), tmp_path / "b").run()       # checkpoints where the signal arrived
    resumed = Trainer(_cfg(f"agent={name}"), tmp_path / "b")
    resumed.run()
    a, b = straight.agent.loss.state_dict(), resumed.agent.loss.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_loaded_agent_acts_like_the_trained_one(tmp_path):
    t = Trainer(_cfg("agent=dqn"), tmp_path)
    t.run()
    cfg, agent = load_agent(tmp_path)
    assert cfg["agent"]["_target_"] == "training.agents.dqn.DQNAgent"
    td = t.eval_env.reset()
    with t.agent.eval_policy() as p1, agent.eval_policy() as p2:
        assert torch.equal(p1(td.clone())["action"], p2(td.clone())["action"])


@pytest.mark.parametrize("overrides, match", [
    (["agent=sac", "value=variance_penalized"], "SACLoss takes the min"),
    (["agent=bc", "buffer=per"], "writes no TD error"),
    (["agent=bc", "buffer=tisb"], "behaviour cloning reads no reward"),
    (["agent=iql", "intrinsic=smirl"], "intrinsic=none"),
    (["agent=dqn", "intrinsic=smirl_latent"], "no latent model"),
    (["agent=dqn", "value=variance_penalized"], "value=variance_penalized_q"),
    (["value=variance_penalized_q"], "value=variance_penalized"),
    (["agent=dqn", "env.action=continuous"], "env.action=discrete"),
    (["agent=sac", "env.action=discrete"], "env.action=continuous"),
])
def test_unsupported_combinations_fail_at_start_up(tmp_path, overrides, match):
    with pytest.raises(ValueError, match=match):
        Trainer(_cfg(*overrides), tmp_path)


def test_offline_agent_without_data_fails_at_start_up(tmp_path):
    cfg = _cfg("agent=iql")
    cfg["data"] = None
    with pytest.raises(ValueError, match="data=mice"):
        Trainer(cfg, tmp_path)


def test_dqn_value_option_swaps_in_the_variance_penalty(tmp_path):
    t = Trainer(_cfg("agent=dqn", "value=variance_penalized_q", "value.alpha=0.5"), tmp_path)
    est = t.agent.loss.value_estimator
    assert isinstance(est, VariancePenalizedTD0Estimator) and est.alpha == 0.5


def test_epsilon_greedy_schedule_and_seeding():
    eg = EpsilonGreedy(10, start=1.0, end=0.1, steps=100, seed=3)
    assert eg.epsilon == 1.0
    greedy = torch.zeros(50, dtype=torch.long)
    a1 = eg(greedy)
    assert (a1 != 0).any()  # ε = 1: random actions
    eg.env_steps = 100
    assert eg.epsilon == pytest.approx(0.1)
    eg.env_steps = 10_000
    assert eg.epsilon == pytest.approx(0.1)
    eg2 = EpsilonGreedy(10, start=1.0, end=0.1, steps=100, seed=3)
    assert torch.equal(eg2(greedy), a1)


def test_bc_fits_the_mouse_actions(tmp_path):
    """A few hundred BC updates on the two mouse episodes raise the training accuracy well above chance."""
    t = Trainer(_cfg("agent=bc", "batch_size=64", "total_steps=300", "eval.every=1000"), tmp_path)
    data = t.rb[:]
    with torch.no_grad():
        before = (t.agent.policy_probs(data).argmax(-1) == data["action"]).float().mean()
    for _ in range(300):
        t._update()
    with torch.no_grad():
        after = (t.agent.policy_probs(data).argmax(-1) == data["action"]).float().mean()
    assert after > max(0.5, before + 0.3)
