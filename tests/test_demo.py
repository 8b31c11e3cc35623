"""Smoke tests of the demo entry point: Hydra compose of every env config, a tiny run, a multirun sweep."""
import json
import pathlib
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir

from cellworld.config import BotEvadeConfig
from cellworld.demo import run

torch.set_num_threads(1)
CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"


def _options(env_cfg) -> dict:
    """The env options of a composed env node (its ``_target_`` is what builds it, not an option)."""
    return {k: v for k, v in env_cfg.items() if k != "_target_"}


@pytest.mark.parametrize("env", sorted(p.stem for p in (CONF / "env").glob("*.yaml")))
def test_every_env_config_composes_into_a_valid_config(env):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="demo", overrides=[f"env={env}"])
    BotEvadeConfig.from_kwargs(**_options(cfg.env))  # raises on unknown keys or bad values


def test_env_group_default_equals_the_dataclass_defaults():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="demo")
    assert BotEvadeConfig.from_kwargs(**_options(cfg.env)) == BotEvadeConfig()


@pytest.mark.parametrize("override, message", [
    ("policy=cautious,policy.dangr=0.3", "dangr"),
    ("policy=cautious,policy.danger=abc", "danger"),
    ("policy=random,policy.danger=0.3", "danger"),   # an option of another policy
])
def test_wrong_policy_key_or_type_fails_at_compose_time(override, message):
    from hydra.errors import ConfigCompositionException

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        with pytest.raises(ConfigCompositionException, match=message):
            compose(config_name="demo", overrides=override.split(","))


def test_policy_is_built_from_its_target():
    from cellworld.demo import make_policy

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="demo", overrides=["policy=cautious", "policy.danger=0.5"])
    assert cfg.policy._target_ == "cellworld.policies.cautious_policy"
    obs = torch.zeros(2, 10)
    obs[:, 0:2] = torch.tensor([0.5, 0.5])
    obs[:, 3:5] = torch.tensor([[0.9, 0.5], [0.8, 0.5]])   # predator seen 0.4 and 0.3 away
    act = make_policy(cfg.policy, 2, torch.Generator().manual_seed(0))(obs)
    assert act[:, 2].tolist() == [1.0, 1.0]                 # both closer than danger=0.5: wait
    cfg.policy.danger = 0.35
    assert make_policy(cfg.policy, 2, torch.Generator())(obs)[:, 2].tolist() == [0.0, 1.0]


@pytest.mark.parametrize("policy", ["random", "straight", "cautious"])
def test_tiny_demo_run_writes_summary_and_gif(tmp_path, policy):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="demo", overrides=[f"policy={policy}", "episodes=2", "num_envs=2",
                                                     "env.max_steps=20", f"gif={policy == 'random'}"])
    s = run(cfg, tmp_path)
    assert s["episodes"] == 2 and 0 <= s["success_rate"] <= 1
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 2
    assert (tmp_path / "episode.gif").exists() == (policy == "random")
    if policy == "straight":
        assert s["mean_steps"] < 20  # runs to the goal (or is stopped by nothing: puffs do not end episodes)


def test_demo_cli_multirun(tmp_path):
    cmd = [sys.executable, "-m", "cellworld.demo", "-m", "policy=straight,cautious", "episodes=1", "num_envs=1",
           "env.max_steps=10", "gif=false", f"hydra.sweep.dir={tmp_path}"]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=CONF.parent, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    summaries = sorted(tmp_path.glob("*/summary.json"))
    assert len(summaries) == 2
    assert {json.loads(p.read_text())["policy"]["_target_"] for p in summaries} == {
        "cellworld.policies.straight_policy", "cellworld.policies.cautious_policy"}   # the builder that ran
