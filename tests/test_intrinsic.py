"""The intrinsic reward is built once per run and the same object reaches the envs, the agent, the buffer and the
segment writer; a config node is refused where the built reward is needed; and debug=tiny SMiRL runs give the
train.csv losses recorded before the reward was built in one place (the refactor changed no number)."""
import csv
import pathlib

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from replay import AddIntrinsicReward, NegativeRewardAmplifier, SMiRLTransform, sampled_reward_keys
from training import setup
from training.intrinsic import SMiRL

CONF = str(pathlib.Path(__file__).resolve().parents[1] / "conf")

AMPLIFIED = ["buffer.transform.out_key=[next,reward_amplified]", "agent.loss.target_reward_key=[next,reward_amplified]"]

#: train.csv of ``debug=tiny`` runs made by the code before this one (rb._transform[0], a reward built per part);
#: bit-identical on the machine that recorded them; the tolerance only absorbs another CPU's float rounding
RECORDED = {
    "smirl": {
        "loss_consistency": [0.137862, 0.121154, 0.08213, 0.064928, 0.090171],
        "loss_reward": [0.174377, 0.169521, 0.164089, 0.158215, 0.152294],
        "loss_value": [0.174172, 0.169244, 0.164012, 0.158327, 0.152637],
        "td_target": [-0.21999, -0.069427, -0.044135, -0.061762, -0.073601],
        "loss_pi": [0.001963, 0.00366, 0.004913, 0.005978, 0.006639],
        "loss_model": [0.48641, 0.45992, 0.410231, 0.38147, 0.395102]},
    "smirl_latent": {
        "loss_consistency": [0.153618, 0.105565, 0.124637, 0.058586, 0.045963],
        "loss_reward": [0.174186, 0.169356, 0.16391, 0.158501, 0.152325],
        "loss_value": [0.174187, 0.1692, 0.163615, 0.158058, 0.151818],
        "td_target": [-0.209726, -0.043076, -0.043912, -0.127333, -0.086405],
        "loss_pi": [0.00192, 0.003381, 0.004532, 0.005434, 0.00614],
        "loss_model": [0.501992, 0.444121, 0.452162, 0.375144, 0.350106]},
    "smirl_tisb": {   # with TISB's amplified reward beside the raw one: the bonus goes on both
        "loss_consistency": [0.140183, 0.063973, 0.039071, 0.054611, 0.061059],
        "loss_reward": [0.174227, 0.169378, 0.164159, 0.158373, 0.152204],
        "loss_value": [0.174381, 0.169921, 0.165127, 0.15996, 0.153922],
        "td_target": [-41.675014, -41.656658, -41.637264, -41.677467, -33.34441],
        "loss_pi": [0.012787, 0.028964, 0.049271, 0.073842, 0.103677],
        "loss_model": [0.488791, 0.403272, 0.368357, 0.372944, 0.367185]},
}


def _cfg(*overrides, resolve=True):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="train", overrides=["debug=tiny", *overrides])
    return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True) if resolve else cfg


def test_one_reward_object_reaches_every_part(tmp_path, monkeypatch):
    from training.trainer import Trainer

    built = []
    real = setup.build
    monkeypatch.setattr(setup, "build", lambda node, group, **run: (
        built.append(group), real(node, group, **run))[1])
    t = Trainer(_cfg("experiment=smirl_tisb", *AMPLIFIED), tmp_path)
    assert built.count("intrinsic") == 1   # make_env (twice), make_agent and make_buffer build none
    reward = t.intrinsic
    assert isinstance(reward, SMiRL)
    for env in (t.env, t.eval_env):   # a density per env, with the reward's options
        assert isinstance(env.transform, SMiRLTransform) and env.transform.coef == reward.coef
    assert t.env.transform is not t.eval_env.transform
    add = t.rb.transform[-1]
    assert isinstance(add, AddIntrinsicReward) and add.mode == reward.mode
    assert isinstance(t.rb.transform[0], NegativeRewardAmplifier)
    assert add.reward_keys == [("next", "reward"), ("next", "reward_amplified")] == sampled_reward_keys(t.rb)
    assert tuple(t.writer.keys[-1:]) == reward.replay_keys


def test_a_config_node_is_refused_where_the_built_reward_is_needed():
    cfg = _cfg("experiment=smirl")
    with pytest.raises(TypeError, match="make_intrinsic"):
        setup.make_env(cfg["env"], 1, "cpu", cfg["intrinsic"])
    with pytest.raises(TypeError, match="make_intrinsic"):
        setup.make_buffer(cfg, "cpu", cfg["intrinsic"])


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_debug_tiny_losses_are_those_recorded(name, tmp_path):
    from training.train import run

    overrides = [f"experiment={name}"] + (AMPLIFIED if name == "smirl_tisb" else [])
    run(_cfg(*overrides, resolve=False), tmp_path)
    with open(tmp_path / "train.csv") as f:
        rows = list(csv.DictReader(f))
    got = {key: [float(r[key]) for r in rows] for key in RECORDED[name]}
    assert got == {key: pytest.approx(v, rel=1e-4, abs=1e-6) for key, v in RECORDED[name].items()}
