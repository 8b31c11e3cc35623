"""Every option in ``conf/`` reaches a parameter of the class its node names, with its default written once (in the
signature), and the schemas come from those signatures: a YAML option the class does not take, or a default
copied into a YAML file, fails here; a misspelt, mistyped or out-of-choice value fails when Hydra composes."""
from __future__ import annotations

import inspect
import pathlib
import re

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from hydra.utils import get_object
from omegaconf import OmegaConf

import training  # noqa: F401  (registers the schemas)

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"
GROUPS = ("agent", "buffer", "value", "intrinsic", "model", "logger", "data", "env")
FILES = [(g, p.stem) for g in GROUPS for p in sorted((CONF / g).glob("*.yaml"))]
EXTRA = {"data": ["agent=iql"]}


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def _params(target: str) -> dict[str, inspect.Parameter]:
    obj = get_object(target)
    fn = obj.__init__ if inspect.isclass(obj) else obj
    params = dict(inspect.signature(fn).parameters)
    params.pop("self", None)
    return params


def _walk(raw, composed, path, out):
    """(path, key, raw value, target) for every key of a raw YAML node whose composed node names a class."""
    target = composed.get("_target_") if hasattr(composed, "get") else None
    for key, value in raw.items():
        if key in ("defaults", "_target_", "_partial_"):
            continue
        if target is not None:
            out.append((f"{path}{key}", key, value, target))
        if isinstance(value, dict) and hasattr(composed, "get") and composed.get(key) is not None:
            _walk(value, composed[key], f"{path}{key}.", out)
    return out


def _options(group, option):
    text = (CONF / group / f"{option}.yaml").read_text()
    raw = OmegaConf.to_container(OmegaConf.load(CONF / group / f"{option}.yaml")) or {}
    cfg = _compose(f"{group}={option}", *EXTRA.get(group, []))
    root = cfg if "@package _global_" in text else cfg[group]
    return _walk(raw, root, "" if "@package _global_" in text else f"{group}.", [])


def _own_node(group: str, option: str) -> dict:
    """The node ``conf/<group>/<option>.yaml`` itself writes (an agent file's ``agent:``), defaults list left out."""
    text = (CONF / group / f"{option}.yaml").read_text()
    data = yaml.safe_load(text) or {}
    if "@package _global_" in text:
        for part in group.split("/"):
            data = data.get(part) or {}
    return {k: v for k, v in data.items() if k != "defaults"}


def _misfits(node: dict, built: dict, where: str, path: str) -> list[str]:
    """The keys of ``node`` that are no option of the class ``built`` names (or one the run binds there), and the
    values that restate the class's default; nested nodes naming a class of their own are checked against it."""
    from training.configs import BOUND, _parameters

    params = {n: p for n, p, _, _ in _parameters(get_object(built["_target_"]))}
    bad = []
    for key, value in node.items():
        if key in ("_target_", "_partial_"):
            continue
        if isinstance(value, dict) and isinstance(built.get(key), dict) and "_target_" in built[key]:
            bad += _misfits(value, built[key], f"{where}.{key}", f"{path}{key}.")
            continue
        p = params.get(key)
        if p is None or p.kind == p.VAR_KEYWORD or key in BOUND.get(where, ()):
            bad.append(f"{path}{key}: not an option of {built['_target_']}")
        elif p.default is not p.empty and (value == p.default or (isinstance(p.default, tuple)
                                                                   and value == list(p.default))):
            bad.append(f"{path}{key}: {value!r} is {built['_target_']}'s default, written twice")
    return bad


def test_every_yaml_value_is_an_option_of_its_class_and_no_default_is_restated():
    """Every file of every group in conf/ (env options, LLM backends and demo policies included, and the nested
    groups: buffer/sampler, agent/loss, ...): each key it writes is an option of the class its node names — the
    class the scan that derives the schemas finds, through the files it extends — and no value is that class's
    default (a default is written once, in the signature)."""
    from training.configs import scan

    found = scan(CONF)
    assert {("env", "botevade"), ("backend", "openai"), ("policy", "cautious"), ("buffer/sampler", "tisb"),
            ("agent/loss", "tdmpc2"), ("agent/planner", "lite"), ("agent", "sac")} <= set(found)
    bad = []
    for (group, option), (where, built) in found.items():
        bad += _misfits(_own_node(group, option), built, where, f"conf/{group}/{option}.yaml: ")
    assert not bad, "\n".join(bad)


def test_composed_nodes_match_their_classes():
    """Every ``_target_`` node of the composed configs (schemas' fields included) names parameters of its class."""
    def nodes(node, path=""):
        if OmegaConf.is_dict(node):
            if "_target_" in node:
                yield path, node
            for k in node:
                yield from nodes(node[k], f"{path}{k}.")

    for group, option in FILES:
        for path, node in nodes(_compose(f"{group}={option}", *EXTRA.get(group, []))):
            params = _params(node._target_)
            if any(p.kind == p.VAR_KEYWORD for p in params.values()):
                continue
            extra = [k for k in node if k not in params and k not in ("_target_", "_partial_")]
            assert not extra, f"{group}={option}: {path} has {extra}, not parameters of {node._target_}"


@pytest.mark.parametrize("override,key", [
    ("buffer.sampler.fill=non_negative", None),                       # TISB's fill: an option of the class
    ("buffer.sampler.fill=everything", "buffer.sampler.fill"),        # a choice outside its Literal
    ("buffer.sampler.fraction=abc", "buffer.sampler.fraction"),
    ("buffer.sampler.fractoin=0.5", "fractoin"),
    ("num_envs=2.5", "num_envs"),
    ("total_steps=240.7", "total_steps"),
    ("eval.episodes=1.5", "eval.episodes"),
    ("seed=x", "seed"),
])
def test_options_are_checked_when_hydra_composes(override, key):
    if key is None:
        assert _compose("buffer=tisb", override).buffer.sampler.fill == "non_negative"
        return
    with pytest.raises(ConfigCompositionException) as e:
        _compose("buffer=tisb", override)
    assert key in str(e.value) + str(e.value.__cause__)


def test_per_and_vp_options_of_their_classes_compose():
    """The drifts that were: PER's anneal_on_sample and the VP target's chunk_rows are options too."""
    assert _compose("buffer=per", "buffer.sampler.anneal_on_sample=false").buffer.sampler.anneal_on_sample is False
    assert _compose("value=variance_penalized", "value.chunk_rows=64").value.chunk_rows == 64


def test_old_spellings_are_refused_with_the_new_one():
    from training.configs import check_spelling

    for old, new in (("buffer.options.fraction=0.3", "buffer.sampler.fraction"),
                     ("buffer.options.amplification=20", "buffer.transform.factor"),
                     ("buffer.amplify_targets=td_target", "agent.loss.target_reward_key")):
        with pytest.raises(SystemExit, match=new.replace(".", r"\.")):
            check_spelling([old])
    check_spelling(["buffer.sampler.fraction=0.3", "experiment=tisb", "buffer.sampler._target_=replay.WindowSampler"])


def test_a_swapped_sampler_trains_and_keeps_the_transform(tmp_path):
    """buffer/sampler=window with buffer=tisb: TISB's amplifier without its rebalancing (the override tisb.yaml
    names), typed by WindowSampler's signature (TISB's fraction is no option of it), and it trains."""
    import torch

    from training.train import run

    torch.set_num_threads(1)
    summary = run(_compose("debug=tiny", "experiment=tisb", "buffer/sampler=window"), str(tmp_path / "run"))
    assert summary["finished"] and summary["updates"] > 0
    cfg = _compose("buffer=tisb", "buffer/sampler=window")
    assert cfg.buffer.sampler._target_ == "replay.WindowSampler" and "fraction" not in cfg.buffer.sampler
    assert cfg.buffer.transform._target_ == "replay.NegativeRewardAmplifier"
    from replay import NegativeRewardAmplifier, TISBSampler, WindowSampler
    from training.setup import make_buffer, make_intrinsic

    built = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    rb = make_buffer(built, "cpu", make_intrinsic(built))       # what the run samples with, not only its config
    assert type(rb.sampler) is WindowSampler and not isinstance(rb.sampler, TISBSampler)
    assert any(isinstance(t, NegativeRewardAmplifier) for t in rb.transform)
    with pytest.raises(ConfigCompositionException, match="fraction"):
        _compose("buffer=tisb", "buffer/sampler=window", "buffer.sampler.fraction=0.3")


def test_a_class_swapped_on_the_command_line_trains_typed_by_its_signature(tmp_path):
    """``buffer.sampler._target_=replay.WindowSampler`` (the override conf/buffer/tisb.yaml names) from the command
    line: the node is typed by WindowSampler's signature, the options the files set for TISB's sampler that
    WindowSampler does not take are dropped and named once (tisb_release's fraction; its weighting is an option of
    both, kept), TISB's amplifier stays, the run trains and its buffer samples with WindowSampler. The same key
    given on the command line is an error, and so is a class the project does not declare."""
    import json
    import os
    import subprocess
    import sys

    from replay import NegativeRewardAmplifier, TISBSampler, WindowSampler
    from training.configs import register_swaps
    from training.setup import make_buffer, make_intrinsic

    root, env = CONF.parent, {**os.environ, "PYTHONPATH": str(CONF.parent)}
    base = [sys.executable, "-m", "training.train", "debug=tiny", "buffer=tisb_release", "progress=false",
            "buffer.sampler._target_=replay.WindowSampler"]
    res = subprocess.run(base + [f"hydra.run.dir={tmp_path / 'run'}"], cwd=root, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.count("dropped buffer.sampler.fraction (") == 1, res.stdout
    stored = yaml.safe_load((tmp_path / "run" / ".hydra" / "config.yaml").read_text())
    sampler = stored["buffer"]["sampler"]
    assert sampler["_target_"] == "replay.WindowSampler" and "fraction" not in sampler and "mode" not in sampler
    assert sampler["weighting"] == "episode" and sampler["slice_len"] == stored["agent"]["horizon"]
    assert stored["buffer"]["transform"]["_target_"] == "replay.NegativeRewardAmplifier"
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["finished"]
    rb = make_buffer(stored, "cpu", make_intrinsic(stored))       # what the run sampled with
    assert type(rb.sampler) is WindowSampler and not isinstance(rb.sampler, TISBSampler)
    assert rb.sampler.weighting == "episode"
    assert any(isinstance(t, NegativeRewardAmplifier) for t in rb.transform)
    for given, message in (([base[-1], "buffer.sampler.fraction=0.3"], "buffer.sampler.fraction: replay.WindowSampler "
                            "(buffer.sampler._target_ on the command line) takes no option 'fraction'"),
                           (["buffer.sampler._target_=os.system"],
                            "buffer.sampler._target_='os.system' is not a class"),
                           (["buffer.sampler._target_=replay.WindowSampler,replay.TISBSampler"], "buffer/sampler=")):
        with pytest.raises(SystemExit, match=re.escape(message)):     # refused before anything is registered
            register_swaps(given)


def test_a_run_directory_of_the_earlier_layout_is_refused_with_the_reason():
    """Configs stored before the nested nodes (``buffer.kind``, ``buffer.options``, ``value.name``) do not resume
    half-understood: start-up says what they are."""
    from training.setup import check_run

    cfg = OmegaConf.to_container(_compose("debug=tiny"), resolve=True, enum_to_str=True)
    check_run(cfg)
    cfg["buffer"] = {"_target_": "replay.buffers.tisb_buffer", "kind": "tisb", "options": {"fraction": 0.5}}
    with pytest.raises(ValueError, match=r"earlier layout \(buffer.options, buffer.kind\)"):
        check_run(cfg)


def test_the_train_command_refuses_an_old_spelling_before_composing():
    import os
    import subprocess
    import sys

    root = CONF.parent
    res = subprocess.run([sys.executable, "-m", "training.train", "buffer=tisb", "buffer.options.fraction=0.3"],
                         cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode != 0 and "use buffer.sampler.fraction" in res.stderr
