"""A run directory is data: a crafted checkpoint ``config``, ``.hydra/config.yaml`` or ``.hydra/overrides.yaml``
makes none of training.train (resume), training.evaluate, training.policy_kl and analysis.analyze call anything
but the project's own classes; ``_target_`` on the command line names only declared classes; stored YAML is
read with a bound on its alias-expanded size, and every walk over a config is linear."""
from __future__ import annotations

import pathlib
import re
import time

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import training  # noqa: F401  (registers the schemas)
from training.checkpoint import non_plain
from training.run_dir import RunDirError, stored_config
from training.targets import TargetError, allowed_targets, check_new_keys, check_targets, load_yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefg", "bcdefgh"))


def _compose(*overrides, name="train", hydra_cfg=False):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides), return_hydra_config=hydra_cfg)


def _evil(marker: pathlib.Path) -> dict:
    """A node that, if instantiated and called, creates ``marker`` (``open(marker, "w")``)."""
    return {"_target_": "builtins.open", "_args_": [str(marker), "w"]}


@pytest.fixture(scope="module")
def tiny_cfg() -> dict:
    return OmegaConf.to_container(_compose("debug=tiny", "agent=dqn"), resolve=True, enum_to_str=True)


def _crafted_run(tmp_path, cfg, marker, where="value") -> pathlib.Path:
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    bad = {**cfg, where: _evil(marker)}
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(bad, sort_keys=False))
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([]))
    torch.save({"config": bad, "agent": {}}, run / "checkpoint.pt")  # weights_only-valid: plain containers only
    return run


def test_allow_list_is_the_projects_own_classes():
    allowed = allowed_targets()
    assert "losses.VariancePenalizedTarget" in allowed["value"] and "replay.TISBSampler" in allowed["buffer"]
    assert "training.agents.tdmpc2.TDMPC2Agent" in allowed["agent"] and "cellworld.BotEvadeEnv" in allowed["env"]
    assert all(t.split(".")[0] in {"training", "losses", "replay", "modules", "cellworld", "llm_agent", "torchrl"}
               for ts in allowed.values() for t in ts)
    check_targets({"value": {"_target_": "losses.VariancePenalizedTarget"}})
    with pytest.raises(TargetError, match=r"agent\._target_='losses.VariancePenalizedTarget' .* for agent"):
        check_targets({"_target_": "losses.VariancePenalizedTarget"}, "agent")   # another group's class
    with pytest.raises(TargetError, match=r"value\.nested\._target_='os.system'"):
        check_targets({"value": {"_target_": "losses.VariancePenalizedTarget", "nested": {"_target_": "os.system"}}})
    with pytest.raises(TargetError, match="interpolation"):
        check_targets({"value": {"alpha": "${oc.env:OPENAI_API_KEY}"}})


def test_resume_of_a_crafted_run_directory_calls_nothing(tmp_path, tiny_cfg):
    from training.train import run

    marker = tmp_path / "ran"
    run_dir = _crafted_run(tmp_path, tiny_cfg, marker)
    with pytest.raises(RunDirError, match=r"config.yaml: value\._target_='builtins.open' is not a class"):
        run(OmegaConf.create(tiny_cfg), str(run_dir), [])
    assert not marker.exists()


@pytest.mark.parametrize("where", ["value", "env", "intrinsic"])
def test_evaluate_and_policy_kl_of_a_crafted_checkpoint_call_nothing(tmp_path, tiny_cfg, where):
    from training.evaluate import load_agent
    from training.policy_kl import kl_table

    marker = tmp_path / "ran"
    run_dir = _crafted_run(tmp_path, tiny_cfg, marker, where)
    with pytest.raises(TargetError, match=rf"checkpoint.pt \(its stored config\): {where}\._target_='builtins.open'"):
        load_agent(run_dir)
    with pytest.raises(TargetError, match="builtins.open"):
        kl_table(str(run_dir), [])
    assert not marker.exists()


def test_command_line_targets_and_new_keys_are_refused(tmp_path):
    from training.train import LaunchError, run

    for given in (["value=variance_penalized", "value._target_=builtins.print"],   # a typed node's target
                  ["+value._target_=builtins.print"]):                              # the empty td node
        with pytest.raises(LaunchError, match="value._target_='builtins.print'"):
            run(_compose("debug=tiny", *given), str(tmp_path / "a"), given)
    given = ["value=variance_penalized", "+value.a=1"]
    with pytest.raises(LaunchError, match=r"\+value\.a: value is typed by .*, which has no option 'a'"):
        run(_compose("debug=tiny", *given), str(tmp_path / "b"), given)
    new = ["++agent.lr=0.1", "seed=2"]                                 # an existing option
    check_new_keys(new, _compose("debug=tiny", *new))
    with pytest.raises(TargetError, match="the config is typed by TrainSchema, which has no option 'new_top_key'"):
        check_new_keys(["+new_top_key=1"], _compose("debug=tiny", "+new_top_key=1"))   # the top level is typed too
    with pytest.raises(TargetError, match=r"agent\.loss is typed by .*, which has no option 'x'"):
        check_new_keys(["++agent.loss.x=1"], _compose("debug=tiny", "++agent.loss.x=1"))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_setup_refuses_an_undeclared_target_wherever_a_node_is_built(tmp_path):
    from training.setup import build

    marker = tmp_path / "ran"
    with pytest.raises(TargetError):
        build(_evil(marker), "value")
    assert not marker.exists()
    assert callable(build({"_target_": "losses.VariancePenalizedTarget", "_partial_": True}, "value"))


def test_llm_backend_and_env_targets_are_checked():
    from llm_agent.factory import make_backend

    with pytest.raises(TargetError, match="backend._target_='os.getcwd'"):
        make_backend({"_target_": "os.getcwd"})
    assert make_backend({"_target_": "llm_agent.backends.FakeBackend"}).name == "fake"


def test_analyze_reads_stored_overrides_as_plain_strings(tmp_path, monkeypatch):
    from analysis.analyze import _overrides_name

    monkeypatch.setenv("MICEBENCH_SECRET_PROBE", "leaked")
    run = tmp_path / "job"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(["x=${oc.env:MICEBENCH_SECRET_PROBE}", "seed=1"]))
    assert _overrides_name(run / "rollouts.traj.pt") == "x=${oc.env:MICEBENCH_SECRET_PROBE}"   # never resolved
    (run / ".hydra" / "overrides.yaml").write_text(BOMB)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="more than .* nodes once YAML aliases are expanded"):
        _overrides_name(run / "rollouts.traj.pt")
    assert time.perf_counter() - t0 < 2


def test_alias_bomb_is_refused_and_every_walk_is_linear(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text(BOMB)
    assert len(BOMB) < 400
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="aliases"):
        load_yaml(path)
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text(BOMB)
    with pytest.raises(RunDirError, match="aliases"):
        stored_config(tmp_path)
    bomb = yaml.safe_load(BOMB)                  # 9^8 leaves once expanded, 73 distinct lists
    assert non_plain({"config": bomb}) is None   # the checkpoint's save-time walk visits each list once
    assert time.perf_counter() - t0 < 2


def _tiny_trainer(cfg, run_dir):
    from training.trainer import Trainer

    return Trainer({**cfg, "progress": False}, run_dir)


def test_checkpoint_mismatch_names_the_file_and_the_first_differing_key(tmp_path, tiny_cfg):
    from training.checkpoint import CheckpointError
    from training.evaluate import load_agent

    trainer = _tiny_trainer(tiny_cfg, tmp_path)
    trainer.save()
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    part = state["agent"]["loss"]
    key = next(k for k, v in part.items() if isinstance(v, torch.Tensor) and v.dim() == 2)
    part[key] = part[key][:, :1].clone()                                     # right structure, wrong shape
    torch.save(state, tmp_path / "checkpoint.pt")
    shape = re.escape(f"['agent']['loss'][{key!r}]: shape [") + r"\d+, 1\]"
    with pytest.raises(CheckpointError, match=rf"checkpoint\.pt: does not fit this run at state{shape}"):
        load_agent(tmp_path)
    with pytest.raises(CheckpointError, match=rf"checkpoint\.pt: does not fit this run at state{shape}"):
        _tiny_trainer(tiny_cfg, tmp_path).load()
    del part[key]                                                             # a missing part
    torch.save(state, tmp_path / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"state\['agent'\]\['loss'\]: missing \["):
        load_agent(tmp_path)


def test_a_checkpoint_config_of_shared_references_is_refused_quickly(tmp_path, tiny_cfg):
    """The pickled form of an alias bomb (shared lists survive ``torch.save``/``load``) in a checkpoint's config."""
    from training.checkpoint import CheckpointError
    from training.evaluate import load_agent

    torch.save({"config": {**tiny_cfg, "notes": yaml.safe_load(BOMB)}, "agent": {}}, tmp_path / "checkpoint.pt")
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt \(its stored config\): more than 100000 nodes"):
        load_agent(tmp_path)
    assert time.perf_counter() - t0 < 2
