"""Components in combination: every valid (agent × buffer × value × intrinsic) trains with debug=tiny, every invalid
one fails at start-up with its reason, and each mechanism keeps its meaning when combined (PER weights change the
loss, TISB labels and amplifies puffs only, the variance penalty changes the target, SMiRL's bonus reaches the
loss)."""
from __future__ import annotations

import itertools
import pathlib

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

from training.trainer import Trainer

CONF = str(pathlib.Path(__file__).resolve().parents[1] / "conf")
AGENTS = ("tdmpc2", "sac", "dqn", "bc", "cql", "iql")
BUFFERS = ("uniform", "per", "tisb")
VALUES = ("td", "variance_penalized", "variance_penalized_q")
INTRINSICS = ("none", "smirl", "smirl_latent")
OFFLINE = ("bc", "cql", "iql")


def _cfg(*overrides) -> dict:
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", *overrides]),
                                      resolve=True, enum_to_str=True)


def refusals(agent, buffer, value, intrinsic) -> list[str]:
    """Why a combination cannot run (empty: it runs), written from what each part needs, not read from the code:
    BC has no TD error (PER) and reads no reward (TISB); TD-MPC2's VP target needs its world model, the Q-learning
    VP estimator a Q network (DQN, CQL); SAC and IQL keep their own targets and BC has none; the latent surprise
    needs TD-MPC2's latent model; fixed data cannot take SMiRL's env transform."""
    out = []
    if agent == "bc" and buffer == "per":
        out.append("writes no TD error")
    if agent == "bc" and buffer == "tisb":
        out.append("reads no reward")
    if value == "variance_penalized" and agent in ("dqn", "cql"):
        out.append("use value=variance_penalized_q")
    if value == "variance_penalized_q" and agent == "tdmpc2":
        out.append("use value=variance_penalized")
    if value != "td" and agent in ("sac", "iql", "bc"):
        out.append("cannot take the value target")
    if intrinsic == "smirl_latent" and agent != "tdmpc2":
        out.append("no latent model")
    if intrinsic == "smirl" and agent in OFFLINE:
        out.append("cannot change it")
    return out


def _combo(agent, buffer, value, intrinsic):
    o = [f"agent={agent}", f"buffer={buffer}", f"value={value}", f"intrinsic={intrinsic}"]
    if value == "variance_penalized":
        o.append("value.grid_size=3")   # the cheap grid
    return o


ALL = list(itertools.product(AGENTS, BUFFERS, VALUES, INTRINSICS))
VALID = [c for c in ALL if not refusals(*c)]
INVALID = [c for c in ALL if refusals(*c)]
#: one valid combination per agent, and each mechanism once, in the default run; the rest are marked slow
SMOKE = {("tdmpc2", "tisb", "variance_penalized", "smirl_latent"), ("tdmpc2", "per", "td", "smirl"),
         ("sac", "per", "td", "smirl"), ("dqn", "tisb", "variance_penalized_q", "smirl"),
         ("bc", "uniform", "td", "none"), ("cql", "per", "variance_penalized_q", "none"), ("iql", "tisb", "td", "none")}


def test_the_spec_allows_what_the_paper_runs():
    assert len(VALID) > 40 and SMOKE <= set(VALID)
    for combo in [("tdmpc2", b, v, i) for b in BUFFERS for v in ("td", "variance_penalized") for i in INTRINSICS]:
        assert combo in VALID


@pytest.mark.parametrize("combo", [pytest.param(c, marks=() if c in SMOKE else pytest.mark.slow) for c in VALID],
                         ids=lambda c: "-".join(c))
def test_every_valid_combination_trains(combo, tmp_path):
    cfg = _cfg(*_combo(*combo), "total_steps=80", "eval.every=1000")
    summary = Trainer(cfg, tmp_path).run()
    assert summary["finished"] and summary["updates"] > 0


@pytest.mark.parametrize("combo", INVALID, ids=lambda c: "-".join(c))
def test_every_invalid_combination_fails_at_start_up_with_its_reason(combo, tmp_path):
    with pytest.raises(ValueError, match="|".join(refusals(*combo))):
        Trainer(_cfg(*_combo(*combo)), tmp_path)
    assert not any(tmp_path.iterdir())


def _filled(overrides, steps=300) -> Trainer:
    """A trainer whose buffer holds ``steps`` env steps of random actions (offline agents: their dataset)."""
    t = Trainer(_cfg(*overrides, f"total_steps={steps}", f"seed_steps={steps}"), "/nonexistent-unused")
    for _ in range(0 if t.offline else steps // t.n):
        t.collect()
    return t


def _perturb(t: Trainer) -> None:
    """TD-MPC2 zero-initialises its reward and Q heads' last layers (uniform logits: every loss term is blind to
    the reward and every Q value 0); random weights make the checks below meaningful."""
    if not hasattr(t.agent, "world_model"):
        return
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in t.agent.world_model.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))


def _total_loss(loss):
    """batch → the sum of the loss's terms, with every random draw (torch's and the loss's own generator) replayed
    identically on each call."""
    gen = getattr(loss, "generator", None)
    state = gen.get_state() if gen is not None else None

    def total(b):
        torch.manual_seed(0)
        if gen is not None:
            gen.set_state(state)
        with torch.no_grad():
            out = loss(b.clone())
        return sum(float(v) for k, v in out.items() if k == "loss" or k.startswith("loss_"))
    return total


# ---------------------------------------------------------------------------------------------- PER
@pytest.mark.parametrize("agent", ["tdmpc2", "sac", "dqn", "cql", "iql"])
def test_per_weights_change_the_loss(agent):
    t = _filled([f"agent={agent}", "buffer=per"])
    h = t.agent.slice_len
    batch, _ = t.rb.sample(return_info=True)
    batch = batch.reshape(-1, h) if h > 1 else batch
    assert "priority_weight" in batch.keys()
    loss = t.agent.loss

    total = _total_loss(loss)
    ones = batch.clone()
    ones["priority_weight"] = torch.ones_like(batch["priority_weight"])
    skewed = batch.clone()
    w = torch.rand(batch.shape[0], generator=torch.Generator().manual_seed(1))
    skewed["priority_weight"] = w.reshape(-1, *([1] * (batch["priority_weight"].dim() - 1))).expand_as(
        batch["priority_weight"]).clone()
    unweighted = batch.exclude("priority_weight")
    assert total(ones) == pytest.approx(total(unweighted), rel=1e-5)
    assert total(skewed) != pytest.approx(total(ones), rel=1e-4)


@pytest.mark.parametrize("agent", ["tdmpc2", "dqn", "sac"])
def test_per_priorities_are_abs_td_error(agent, tmp_path):
    t = _filled([f"agent={agent}", "buffer=per"])
    h = t.agent.slice_len
    batch = t.rb.sample()
    batch = batch.reshape(-1, h) if h > 1 else batch
    _, priority = t.agent.update(batch)
    assert priority.shape == (batch.shape[0],) and (priority >= 0).all()
    if agent == "dqn":  # torchrl writes δ² for DQN: the priority is its square root
        q = t.agent.loss.value_network(batch.clone()).get("chosen_action_value")
        assert priority.max() < 10 * q.abs().max() + 10


def test_per_beta_reaches_one_at_the_last_update(tmp_path):
    for ratio in ("0.5", "0.25", "1.0"):
        t = Trainer(_cfg("buffer=per", f"utd_ratio={ratio}", "total_steps=200", "eval.every=1000"), tmp_path / ratio)
        summary = t.run()
        sampler = t.rb.sampler
        assert sampler._steps == summary["updates"] and sampler.beta == pytest.approx(1.0)
        t2 = Trainer(_cfg("buffer=per", f"utd_ratio={ratio}", "total_steps=200"), tmp_path / f"b{ratio}")
        assert t2.rb.sampler.beta_steps == summary["updates"]


# ---------------------------------------------------------------------------------------------- TISB × SMiRL
@pytest.mark.parametrize("agent", ["dqn", "tdmpc2"])
def test_tisb_with_smirl_labels_and_amplifies_puffs_only(agent):
    t = _filled([f"agent={agent}", "buffer=tisb", "intrinsic=smirl", "intrinsic.coef=0.05"], steps=600)
    stored = t.rb.storage[: len(t.rb)]
    reward, bonus = stored["next", "reward"].flatten(), stored["next", "smirl_bonus"].flatten()
    assert set(reward.unique().tolist()) <= {-1.0, 0.0, 1.0}                      # the task reward only
    assert ((bonus < 0) & (reward == 0)).any(), "the random policy should give negative bonuses without puffs"
    assert (reward < 0).any(), "no puff in 600 random steps"
    h = t.agent.slice_len
    batch, info = t.rb.sample(return_info=True)
    idx = batch["index"].reshape(-1, h)
    task = t.rb.storage[idx.flatten()]["next", "reward"].reshape(-1, h)
    puffed = (task < 0).any(-1).float().mean()
    assert float(info["negative_share"]) == pytest.approx(float(puffed))         # labels = windows with a puff
    got = batch["next", "reward"].reshape(-1, h)
    b = t.rb.storage[idx.flatten()]["next", "smirl_bonus"].reshape(-1, h)
    expect = torch.where(task < 0, task * 200.0, task) + b                       # puffs × 200, then the bonus
    torch.testing.assert_close(got, expect)


def test_tisb_share_for_model_free_is_per_transition():
    t = _filled(["agent=dqn", "buffer=tisb"])
    assert t.rb.sampler.weighting == "window" and t.rb.sampler.slice_len == 1


# ---------------------------------------------------------------------------------------------- VP
@pytest.mark.parametrize("agent", ["tdmpc2", "dqn", "cql"])
def test_variance_penalty_changes_the_target(agent):
    plain = _filled([f"agent={agent}"], steps=200)
    grid = ["value.grid_size=3"] if agent == "tdmpc2" else []    # the (x, y, wait) grid is TD-MPC2's action set
    value = "value=variance_penalized" if agent == "tdmpc2" else "value=variance_penalized_q"
    vp = _filled([f"agent={agent}", value, *grid, "value.alpha=1.0"], steps=200)
    h = plain.agent.slice_len
    batch = plain.rb.sample()
    batch = batch.reshape(-1, h) if h > 1 else batch
    _perturb(plain)
    vp.agent.load_state_dict(plain.agent.state_dict())                            # same weights
    if agent == "tdmpc2":
        z = plain.agent.world_model.encode(batch["next", "observation"][:, 0])
        r, term = batch["next", "reward"][:, 0], batch["next", "terminated"][:, 0]
        nxt = TensorDict({("next", "tdmpc2", "latent"): z, ("next", "reward"): r, ("next", "terminated"): term},
                         z.shape[:-1])
        torch.manual_seed(0)
        y_td = plain.agent.loss.value_estimator.value_estimate(nxt)
        torch.manual_seed(0)
        y_vp = vp.agent.loss.value_estimator.value_estimate(nxt)
        penalty = vp.agent.loss.value_estimator.penalty(z)
    else:
        y_td = plain.agent.loss.value_estimator.value_estimate(batch.clone())
        y_vp = vp.agent.loss.value_estimator.value_estimate(batch.clone())
        penalty = y_td - y_vp
    penalty = penalty.detach()
    assert (penalty >= 0).all() and penalty.max() > 0
    assert (y_vp <= y_td + 1e-5).all() and not torch.allclose(y_vp, y_td)


# ---------------------------------------------------------------------------------------------- SMiRL
@pytest.mark.parametrize("agent", ["dqn", "sac", "tdmpc2"])
def test_smirl_bonus_reaches_the_loss(agent):
    t = _filled([f"agent={agent}", "intrinsic=smirl", "intrinsic.coef=1.0"])
    _perturb(t)
    h = t.agent.slice_len
    batch = t.rb.sample()
    batch = batch.reshape(-1, h) if h > 1 else batch
    stored = t.rb.storage[batch["index"].flatten()]
    torch.testing.assert_close(batch["next", "reward"].flatten(),
                               (stored["next", "reward"] + stored["next", "smirl_bonus"]).flatten())
    assert (stored["next", "smirl_bonus"] != 0).any()
    no_bonus = batch.clone()
    no_bonus["next", "reward"] = stored["next", "reward"].reshape(no_bonus["next", "reward"].shape)

    total = _total_loss(t.agent.loss)
    assert total(batch) != pytest.approx(total(no_bonus), rel=1e-4)


@pytest.mark.parametrize("agent", ["tdmpc2", "dqn"])
def test_trainer_update_writes_priorities_into_the_per_sampler(agent):
    """The trainer's update sends the agent's |TD error| through update_tensordict_priority into the sampler: the
    priorities of the sampled windows change (new rows start at the maximum), the others stay."""
    t = _filled([f"agent={agent}", "buffer=per"])
    before = t.rb.sampler.priorities.clone()
    t._update()
    after = t.rb.sampler.priorities
    changed = after != before
    assert 0 < int(changed.sum()) <= t.rb.batch_size
