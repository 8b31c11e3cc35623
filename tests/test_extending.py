"""docs/EXTENDING.md's worked examples, run: a new sampler and a new value estimator, each one class (plus its
schema) and one YAML, composed by Hydra and trained by the unchanged training loop."""
from __future__ import annotations

import pathlib
import shutil
from dataclasses import dataclass, field

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from losses.value_estimators import LatentTDTarget
from replay import WindowSampler, window_buffer
from training.configs import register_configs
from training.trainer import Trainer

CONF = pathlib.Path(__file__).resolve().parents[1] / "conf"


# ---------------------------------------------------------------------------------------------- a sampler
class ThinnedSampler(WindowSampler):
    """Uniform windows, drawn only among the valid starts whose storage row is a multiple of ``stride``."""

    def __init__(self, slice_len: int = 3, *, stride: int = 2):
        super().__init__(slice_len, weighting="window")
        if int(stride) < 1:
            raise ValueError(f"stride must be >= 1, got {stride}")
        self.stride = int(stride)

    def sample(self, storage, batch_size):
        idx = self._index(storage)
        self._check_sampleable(idx)
        starts = idx.starts[idx.starts % self.stride == 0]
        pick = starts[self._randint(starts.numel(), self._num_windows(batch_size))]
        return self._expand(pick), {}


def thinned_buffer(capacity, batch_size, slice_len=3, device="cpu", seed=None, *, stride=2):
    return window_buffer(ThinnedSampler(slice_len, stride=stride), capacity, batch_size, slice_len, device, seed)


@dataclass
class ThinnedOptions:
    stride: int = 2


@dataclass
class ThinnedBufferConfig:
    _target_: str = "test_extending.thinned_buffer"
    kind: str = "uniform"          # asks nothing of the agent: every agent that takes buffer=uniform takes it
    options: ThinnedOptions = field(default_factory=ThinnedOptions)


THINNED_YAML = """\
# Uniform windows over every stride-th storage row.
defaults:
  - base_thinned
  - _self_
_target_: test_extending.thinned_buffer
kind: uniform
options:
  stride: 2
"""


# ---------------------------------------------------------------------------------------------- a value estimator
class ClippedTDTarget(LatentTDTarget):
    """TD-MPC2's target with the bootstrap value clipped to [low, high]."""

    def __init__(self, world_model, gamma=0.99, generator=None, *, low=-10.0, high=10.0):
        super().__init__(world_model, gamma, generator)
        self.low, self.high = float(low), float(high)

    def next_value(self, next_z):
        return super().next_value(next_z).clamp(self.low, self.high)


@dataclass
class ClippedTD:
    low: float = -10.0
    high: float = 10.0

    def for_world_model(self, world_model, gamma, generator=None):
        return ClippedTDTarget(world_model, gamma, generator, low=self.low, high=self.high)


@dataclass
class ClippedTDConfig(ClippedTD):
    _target_: str = "test_extending.ClippedTD"
    name: str = "td"               # the agents' check: a TD target (the agents that take value=td take it)


CLIPPED_YAML = """\
# TD-MPC2's target with the bootstrap value clipped.
defaults:
  - base_clipped_td
  - _self_
_target_: test_extending.ClippedTD
name: td
high: 1.0
"""


@pytest.fixture
def conf(tmp_path):
    """conf/ plus the two new YAML files, and their schemas registered."""
    shutil.copytree(CONF, tmp_path / "conf")
    (tmp_path / "conf" / "buffer" / "thinned.yaml").write_text(THINNED_YAML)
    (tmp_path / "conf" / "value" / "clipped_td.yaml").write_text(CLIPPED_YAML)
    register_configs({("buffer", "thinned"): ThinnedBufferConfig, ("value", "clipped_td"): ClippedTDConfig})
    return str(tmp_path / "conf")


def _cfg(conf, *overrides) -> dict:
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", *overrides]),
                                      resolve=True, enum_to_str=True)


def test_docs_show_the_tested_yaml():
    doc = (CONF.parent / "docs" / "EXTENDING.md").read_text()
    for yaml_text in (THINNED_YAML, CLIPPED_YAML):
        assert yaml_text.replace("test_extending.", "mypkg.") in doc


def test_a_new_sampler_is_one_class_and_one_yaml(conf, tmp_path):
    cfg = _cfg(conf, "buffer=thinned", "buffer.options.stride=3", "total_steps=120", "eval.every=1000")
    t = Trainer(cfg, tmp_path / "run")
    assert isinstance(t.rb.sampler, ThinnedSampler) and t.rb.sampler.stride == 3
    assert t.run()["updates"] > 0
    starts = t.rb.sample()["index"].reshape(-1, t.agent.slice_len)[:, 0]
    assert (starts % 3 == 0).all()
    with pytest.raises(ConfigCompositionException):
        _cfg(conf, "buffer=thinned", "buffer.options.strid=3")          # a wrong key fails at compose time
    with pytest.raises(ConfigCompositionException):
        _cfg(conf, "buffer=thinned", "buffer.options.stride=abc")       # and so does a wrong type


def test_a_new_value_estimator_is_one_class_and_one_yaml(conf, tmp_path):
    t = Trainer(_cfg(conf, "value=clipped_td", "total_steps=120", "eval.every=1000"), tmp_path / "run")
    est = t.agent.loss.value_estimator
    assert isinstance(est, ClippedTDTarget) and est.high == 1.0
    z = torch.randn(4, t.agent.world_model.config.latent_dim)
    assert (est.next_value(z) <= 1.0).all()
    assert t.run()["updates"] > 0
