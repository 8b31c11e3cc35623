"""bf16 autocast (``agent.precision=bf16``): fp32 stays bit-identical, bf16's per-op error is bounded, and the
delicate parts (two-hot, SimNorm, policy head) stay fp32."""
import pathlib

import pytest
import torch
from tensordict import TensorDict

from modules import ModelConfig, MPPIPlanner, WorldModel, autocast

torch.set_num_threads(1)
CFG = ModelConfig(obs_dim=10, latent_dim=32, enc_dim=64, mlp_dim=64, num_q=3)


def _model():
    torch.manual_seed(0)
    wm = WorldModel(CFG).eval()
    for p in wm.parameters():  # non-trivial outputs (the zero-initialised last layers would hide errors)
        p.data.add_(0.05 * torch.randn_like(p))
    return wm


def test_fp32_region_is_a_no_op_and_bad_precision_fails():
    assert autocast("cpu", "fp32").__class__.__name__ == "nullcontext"
    with pytest.raises(ValueError, match="precision must be one of"):
        autocast("cpu", "fp16")
    with pytest.raises(ValueError, match="precision must be one of"):
        MPPIPlanner(_model(), precision="half")


def test_bf16_per_op_error_is_bounded_and_outputs_stay_fp32():
    wm = _model()
    g = torch.Generator().manual_seed(1)
    obs, a = torch.rand(64, 10, generator=g), torch.rand(64, 3, generator=g) * 2 - 1
    eps = torch.randn(64, 3, generator=g)

    def outputs():
        z = wm.encode(obs)
        return {"latent": z, "next": wm.next(z, a), "reward": wm.twohot.decode(wm.reward_logits(z, a)),
                "q": wm.q(z, a, reduce="all"), "pi": wm.pi(z, noise=eps)[0]}

    with torch.no_grad():
        ref = outputs()
        with autocast("cpu", "bf16"):
            low = outputs()
    for key, x in low.items():
        assert x.dtype == torch.float32, key  # SimNorm, two-hot decode and the policy head return fp32
        err = (x - ref[key]).abs().max().item()
        scale = ref[key].abs().max().item()
        # bf16 keeps 8 mantissa bits (relative rounding 2^-9); three layers of products stay within ~3 % of scale
        assert err <= 0.03 * scale + 1e-3, (key, err, scale)


def test_bf16_update_losses_close_to_fp32():
    from losses import LatentTDTarget, TDMPC2Loss

    def loss_values(precision):
        wm = _model().train()
        loss = TDMPC2Loss(wm, seed=0)
        loss.make_value_estimator(LatentTDTarget(wm, loss.discount, loss.generator))
        g = torch.Generator().manual_seed(2)
        b, h = 32, 3
        batch = TensorDict({"observation": torch.rand(b, h, 10, generator=g), "action": torch.rand(b, h, 3, generator=g),
                            "next": {"observation": torch.rand(b, h, 10, generator=g),
                                     "reward": torch.rand(b, h, 1, generator=g) - 0.5,
                                     "terminated": torch.zeros(b, h, 1, dtype=torch.bool),
                                     "done": torch.zeros(b, h, 1, dtype=torch.bool)}}, [b, h])
        with autocast("cpu", precision):
            out = loss(batch)
        total = sum(out[k] for k in ("loss_consistency", "loss_reward", "loss_value", "loss_pi"))
        total.backward()
        grads = torch.cat([p.grad.flatten() for p in wm.parameters() if p.grad is not None])
        return {k: float(v.detach()) for k, v in out.items()}, grads

    (ref, g_ref), (low, g_low) = loss_values("fp32"), loss_values("bf16")
    for key in ("loss_consistency", "loss_reward", "loss_value"):
        assert low[key] == pytest.approx(ref[key], rel=0.03, abs=1e-3), key
    assert bool(torch.isfinite(g_low).all())
    cos = torch.nn.functional.cosine_similarity(g_ref, g_low, dim=0).item()
    assert cos > 0.99, cos


def test_agent_precision_option_reaches_planner_and_update():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from training.setup import make_agent, make_env, make_intrinsic

    conf = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", "agent.precision=bf16"]),
                                     resolve=True, enum_to_str=True)
    intrinsic = make_intrinsic(cfg)   # one reward for the env and the agent
    env = make_env(cfg["env"], 2, "cpu", intrinsic)
    agent = make_agent(cfg, env, "cpu", intrinsic)
    assert agent.planner.precision == "bf16"
    td = env.reset().set("is_init", torch.ones(2, 1, dtype=torch.bool))
    action = agent.act(td, explore=True)["action"]
    assert action.dtype == torch.float32 and bool(((action >= 0) & (action <= 1)).all())


def test_auto_precision_follows_the_hardware(monkeypatch):
    from modules.precision import resolve_precision

    assert resolve_precision("fp32", "cpu") == ("fp32", "as configured")
    assert resolve_precision("bf16", "cpu") == ("bf16", "as configured")
    assert resolve_precision("auto", "cuda")[0] == "bf16"               # no CUDA needed: only the device type is read
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    precision, why = resolve_precision("auto", "cpu")
    assert precision == "fp32" and "without bf16 units" in why
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    precision, why = resolve_precision("auto", "cpu")
    assert precision == "bf16" and "amx" in why
    with pytest.raises(ValueError, match="resolved precision"):
        autocast("cpu", "auto")
    assert MPPIPlanner(_model(), precision="auto").precision in ("fp32", "bf16")


def test_auto_precision_is_recorded_in_the_run_summary(tmp_path):
    import json

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from modules.precision import resolve_precision
    from training.trainer import Trainer

    conf = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", "agent.precision=auto",
                                                                             "total_steps=24", "eval.episodes=1"]),
                                     resolve=True, enum_to_str=True)
    Trainer(cfg, tmp_path).run()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["precision"], summary["precision_reason"]) == resolve_precision("auto", "cpu")


def test_the_bf16_check_study_composes():
    from hydra import compose, initialize_config_dir

    from study.reproduce import condition_overrides, load_study

    conf = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
    study = load_study("precision")
    conditions = condition_overrides(study, "cpu", [])
    assert set(conditions) == {"fp32", "bf16"} and len(study["seeds"]) >= 3
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        for name, overrides in conditions.items():
            assert compose(config_name="train", overrides=list(overrides)).agent.precision == name
