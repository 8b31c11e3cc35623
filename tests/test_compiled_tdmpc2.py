"""``agent.compile``: the compiled loss (``losses.CompiledTDMPC2Loss``) gives TD-MPC2's update.

The cheap tests run its two parts eagerly (``compile=False``) against ``TDMPC2Loss`` through whole agent updates
(both settings of the reference run: plain TD target with dropout; VP target, latent surprise, PER weights, the
fork's ``min`` / ``fork`` options), so the maths and the generator's stream are checked in the default suite; the
slow test compiles it (about 1.5 CPU-minutes per setting with an empty inductor cache; 4.5 min wall for both on
2 loaded cores) and compares with eager updates.
"""
from __future__ import annotations

import pytest
import torch

from losses import CompiledTDMPC2Loss
from tests.test_tdmpc2_agent import SETTINGS, _batch, build_agent


def _pair(name: str, model_overrides: dict | None = None, seed: int = 3):
    model, agent_cfg, value, extra = SETTINGS[name]
    model = {**model, **(model_overrides or {})}
    return [build_agent(model, agent_cfg, value, seed=seed, **extra) for _ in range(2)]


def _updates(agent, steps: int, weighted: bool) -> list:
    torch.manual_seed(0)   # Q-head dropout draws from the global generator
    g = torch.Generator().manual_seed(11)
    return [agent.update(_batch(g, weighted=weighted)) for _ in range(steps)]


def _assert_same_updates(plain, other, weighted: bool, steps: int, rtol: float, atol: float) -> None:
    ref, got = _updates(plain, steps, weighted), _updates(other, steps, weighted)
    for (m_ref, p_ref), (m_got, p_got) in zip(ref, got):
        assert list(m_got) == list(m_ref)                      # same metrics, same order (train.csv's columns)
        for k in m_ref:
            assert m_got[k] == pytest.approx(m_ref[k], rel=rtol, abs=atol), k
        torch.testing.assert_close(p_got, p_ref, rtol=rtol, atol=atol)
    for (name, a), b in zip(plain.world_model.state_dict().items(), other.world_model.state_dict().values()):
        torch.testing.assert_close(b, a, rtol=rtol, atol=atol, msg=name)
    assert torch.equal(plain.loss.generator.get_state(), other.loss.generator.get_state())  # same draws made


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_eager_parts_give_the_loss_updates(name):
    plain, other = _pair(name)
    other._loss = CompiledTDMPC2Loss(other.loss, compile=False)
    _assert_same_updates(plain, other, weighted=name == "fork_vp", steps=3, rtol=1e-5, atol=1e-6)


def test_compile_option_defaults_off_and_refuses_bf16():
    plain, _ = _pair("official")
    assert plain.compile is False and plain._loss is plain.loss
    model, agent_cfg, value, extra = SETTINGS["official"]
    with pytest.raises(ValueError, match="fp32 only"):
        build_agent(model, {**agent_cfg, "precision": "bf16", "compile": True}, value, seed=0, **extra)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_compiled_update_equals_eager(name, tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path))   # not the user's cache
    model, agent_cfg, value, extra = SETTINGS[name]
    model = {**model, "dropout": 0.0}    # compiled dropout masks differ from eager ones
    plain = build_agent(model, agent_cfg, value, seed=3, **extra)
    compiled = build_agent(model, {**agent_cfg, "compile": True}, value, seed=3, **extra)
    assert isinstance(compiled._loss, CompiledTDMPC2Loss)
    _assert_same_updates(plain, compiled, weighted=name == "fork_vp", steps=2, rtol=1e-4, atol=1e-5)
