"""TD-MPC2 loss and the TD targets: gradients, targets against brute force, VP in a stock torchrl loss."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss

from losses import LatentTDTarget, TDMPC2Loss, VariancePenalizedTarget, VariancePenalizedTD0Estimator, variance_over
from modules import ModelConfig, WorldModel

TINY = dict(latent_dim=16, enc_dim=32, mlp_dim=32, num_q=3, num_bins=21, dropout=0.0)


def _randomise(wm):
    """Non-zero output layers, so Q values and rewards differ between heads and actions."""
    torch.manual_seed(0)
    for w in wm.q_ensemble.weights:
        torch.nn.init.normal_(w, std=0.3)
    wm.target_qs.load_state_dict(wm.q_ensemble.state_dict())
    return wm


def _next(z, reward, terminated) -> TensorDict:
    """What a TD target reads: next latents, rewards and termination flags under ``"next"``."""
    return TensorDict({("next", "tdmpc2", "latent"): z, ("next", "reward"): reward,
                       ("next", "terminated"): terminated}, z.shape[:-1])


def _batch(b=8, h=3, obs=10):
    g = torch.Generator().manual_seed(1)
    return TensorDict({
        "observation": torch.randn(b, h, obs, generator=g), "action": torch.rand(b, h, 3, generator=g),
        ("next", "observation"): torch.randn(b, h, obs, generator=g),
        ("next", "reward"): -(torch.rand(b, h, 1, generator=g) < 0.3).float(),
        ("next", "terminated"): torch.rand(b, h, 1, generator=g) < 0.2}, [b, h])


def test_one_backward_feeds_each_optimiser_its_own_loss():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    loss = TDMPC2Loss(wm)
    batch = _batch()
    out = loss(batch)
    assert set(out.keys()) >= {"loss_consistency", "loss_reward", "loss_value", "loss_pi"}
    out["loss_pi"].backward(retain_graph=True)
    groups = wm.model_parameters()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in groups["encoder"] + groups["model"])
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in groups["policy"])
    wm.zero_grad()
    (out["loss_consistency"] + out["loss_reward"] + out["loss_value"]).backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in groups["policy"])
    assert all(p.grad is not None for p in groups["encoder"])
    td_error = batch["td_error"]                          # written into the batch, like torchrl's losses
    assert td_error.shape == (8, 3, 1) and (td_error == td_error[:, :1]).all() and (td_error >= 0).all()


def test_loss_keys_are_renamed_with_set_keys():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    batch = _batch()
    base = TDMPC2Loss(wm, seed=0)(batch.clone())
    renamed = batch.clone()
    renamed.rename_key_(("next", "reward"), ("next", "r"))
    renamed.rename_key_("observation", "obs")
    loss = TDMPC2Loss(wm, seed=0)
    loss.set_keys(reward=("next", "r"), target_reward=("next", "r"), observation="obs", priority="prio")
    out = loss(renamed)
    for k in ("loss_consistency", "loss_reward", "loss_value"):
        torch.testing.assert_close(out[k], base[k])
    assert "prio" in renamed.keys()
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(not_a_key="x")


def test_td_target_is_min_of_two_target_heads_and_masks_termination():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    est = LatentTDTarget(wm, gamma=0.9, generator=torch.Generator().manual_seed(5))
    z = wm.encode(torch.randn(6, 10))
    r, term = torch.randn(6, 1), torch.tensor([[True], [False]] * 3)
    td = _next(z, r, term)
    y = est.value_estimate(td)
    assert "value_target" not in td.keys() and y.shape == (6, 1)
    g = torch.Generator().manual_seed(5)
    a, _ = wm.pi(z, generator=g)
    heads = torch.randperm(3, generator=g)[:2]
    q = wm.twohot.decode(wm.target_qs(torch.cat([z, a], -1)))[heads].min(0).values
    torch.testing.assert_close(y, r + 0.9 * (~term).float() * q)
    # forward writes the target under value_target; without latents it encodes the next observations
    obs_td = TensorDict({("next", "observation"): torch.randn(6, 10), ("next", "reward"): r,
                         ("next", "terminated"): term}, [6])
    est.generator.manual_seed(5)
    written = est(obs_td)["value_target"]
    est.generator.manual_seed(5)
    torch.testing.assert_close(written, est.value_estimate(_next(wm.encode(obs_td["next", "observation"]), r, term)))
    assert est.in_keys == [("next", "tdmpc2", "latent"), ("next", "reward"), ("next", "terminated")]
    assert est.out_keys == ["value_target"]
    with pytest.raises(TypeError, match="target_params"):
        est.value_estimate(td, target_params=td)


def test_variance_penalized_target_equals_brute_force_loop():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    est = VariancePenalizedTarget(wm, gamma=0.9, generator=torch.Generator().manual_seed(5), alpha=0.2,
                                  grid_size=4, max_variance=1000.0)
    z = wm.encode(torch.randn(5, 10))
    penalty = est.penalty(z)
    lin = torch.linspace(0, 1, 4)
    for b in range(5):
        values = []
        for x in lin:
            for y_ in lin:
                a_env = torch.tensor([x, y_, 1.0])
                for k in range(3):
                    logits = wm.q_ensemble(torch.cat([z[b], wm.to_agent(a_env)])[None])[k]
                    values.append(wm.twohot.decode(logits).item())
        expected = 0.2 * min(torch.tensor(values).var(unbiased=True).item(), 1000.0)
        assert penalty[b].item() == pytest.approx(expected, rel=1e-4, abs=1e-6)
    chunked = VariancePenalizedTarget(wm, gamma=0.9, grid_size=4, chunk_rows=20)  # 1 state per chunk
    torch.testing.assert_close(chunked.penalty(z), penalty)
    # the target subtracts the penalty inside the discount
    r, term = torch.zeros(5, 1), torch.zeros(5, 1, dtype=torch.bool)
    plain = LatentTDTarget(wm, 0.9, torch.Generator().manual_seed(5)).value_estimate(_next(z, r, term))
    torch.testing.assert_close(est.value_estimate(_next(z, r, term)), plain - 0.9 * penalty)


def test_variance_modes():
    v = torch.randn(3, 4, 6, 1)  # K heads, B states, G actions
    torch.testing.assert_close(variance_over(v, "joint")[0], v[:, 0].flatten().var().reshape(1))
    torch.testing.assert_close(variance_over(v, "ensemble"), v.var(0).mean(-2))
    torch.testing.assert_close(variance_over(v, "actions"), v.var(-2).mean(0))
    with pytest.raises(ValueError):
        variance_over(v, "both")


def test_make_value_estimator_swaps_the_target_and_rejects_unknown():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    loss = TDMPC2Loss(wm)
    assert isinstance(loss.value_estimator, LatentTDTarget) and loss.value_estimator.gamma == loss.discount
    vp = VariancePenalizedTarget(wm, loss.discount, loss.generator, alpha=0.1, grid_size=3)
    assert loss.make_value_estimator(vp).value_estimator is vp
    assert torch.isfinite(sum(v for k, v in loss(_batch()).items() if k.startswith("loss_")))
    loss.make_value_estimator(VariancePenalizedTarget, grid_size=3, alpha=0.2)  # a subclass, built on the loss's model
    assert isinstance(loss.value_estimator, VariancePenalizedTarget) and loss.value_estimator.alpha == 0.2
    with pytest.raises(TypeError, match="LatentTDTarget instance or subclass"):
        loss.make_value_estimator("variance_penalized")
    with pytest.raises(TypeError, match="constructor"):
        loss.make_value_estimator(vp, alpha=0.3)


def test_is_weights_scale_the_model_losses():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    batch = _batch()
    base = TDMPC2Loss(wm, seed=0)(batch.clone())
    batch["priority_weight"] = torch.full((8, 3), 2.0)
    doubled = TDMPC2Loss(wm, seed=0)(batch)
    for key in ("loss_consistency", "loss_reward", "loss_value"):
        torch.testing.assert_close(doubled[key], 2 * base[key])


def test_latent_surprise_lowers_the_td_target():
    wm = _randomise(WorldModel(ModelConfig(**TINY)))
    plain = TDMPC2Loss(wm, seed=0)(_batch())
    surprised = TDMPC2Loss(wm, seed=0, surprise_coef=10.0)(_batch())
    assert surprised["surprise"] > 0 and surprised["td_target"] < plain["td_target"]


def test_variance_penalized_estimator_in_a_stock_dqn_loss():
    torch.manual_seed(0)
    n_actions = 5
    net = torch.nn.Linear(4, n_actions)
    actor = QValueActor(net, in_keys=["observation"], action_space="one-hot")
    loss = DQNLoss(actor, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(VariancePenalizedTD0Estimator, gamma=0.9, value_network=actor, alpha=0.5)
    b = 6
    td = TensorDict({"observation": torch.randn(b, 4),
                     "action": torch.nn.functional.one_hot(torch.randint(n_actions, (b,)), n_actions),
                     ("next", "observation"): torch.randn(b, 4), ("next", "reward"): torch.randn(b, 1),
                     ("next", "done"): torch.zeros(b, 1, dtype=torch.bool),
                     ("next", "terminated"): torch.zeros(b, 1, dtype=torch.bool)}, [b])
    out = loss(td.clone())
    with torch.no_grad():
        q_next = net(td["next", "observation"])  # the target net starts as a copy of the online net
        target = td["next", "reward"].squeeze(-1) + 0.9 * (q_next.max(-1).values - 0.5 * q_next.var(-1))
        q = (net(td["observation"]) * td["action"]).sum(-1)
    torch.testing.assert_close(out["loss"], torch.nn.functional.mse_loss(q, target))  # DQNLoss default: l2


def _discrete_batch(b: int = 6) -> TensorDict:
    """b one-step transitions with 4-d observations and 5 one-hot actions (draws from the global generator)."""
    return TensorDict({"observation": torch.randn(b, 4),
                       "action": torch.nn.functional.one_hot(torch.randint(5, (b,)), 5),
                       ("next", "observation"): torch.randn(b, 4), ("next", "reward"): torch.randn(b, 1),
                       ("next", "done"): torch.zeros(b, 1, dtype=torch.bool),
                       ("next", "terminated"): torch.zeros(b, 1, dtype=torch.bool)}, [b])


@pytest.mark.parametrize("double", [False, True])
def test_zero_penalty_equals_stock_td0_in_dqn(double):
    torch.manual_seed(0)
    net = torch.nn.Linear(4, 5)
    actor = QValueActor(net, in_keys=["observation"], action_space="one-hot")
    td = _discrete_batch()
    stock = DQNLoss(actor, action_space="one-hot", delay_value=True, double_dqn=double)
    stock.make_value_estimator(gamma=0.9)
    ours = DQNLoss(actor, action_space="one-hot", delay_value=True, double_dqn=double)
    ours.make_value_estimator(VariancePenalizedTD0Estimator, gamma=0.9, value_network=actor, alpha=0.0)
    torch.testing.assert_close(ours(td.clone())["loss"], stock(td.clone())["loss"])
    penalised = DQNLoss(actor, action_space="one-hot", delay_value=True, double_dqn=double)
    penalised.make_value_estimator(VariancePenalizedTD0Estimator, gamma=0.9, value_network=actor, alpha=1.0)
    assert not torch.allclose(penalised(td.clone())["loss"], stock(td.clone())["loss"])


def test_variance_penalized_estimator_in_a_stock_discrete_cql_loss():
    """Through ``make_value_estimator``: α = 0 gives the stock TD(0) target of DiscreteCQLLoss, α > 0 lowers it."""
    from torchrl.objectives import DiscreteCQLLoss

    torch.manual_seed(0)
    actor = QValueActor(torch.nn.Linear(4, 5), in_keys=["observation"], action_space="one-hot")
    td = _discrete_batch()
    out = {}
    for name, alpha in (("stock", None), ("zero", 0.0), ("penalised", 1.0)):
        loss = DiscreteCQLLoss(actor, action_space="one-hot", delay_value=True)
        if alpha is None:
            loss.make_value_estimator(gamma=0.9)
        else:
            loss.make_value_estimator(VariancePenalizedTD0Estimator, gamma=0.9, value_network=loss.value_network,
                                      alpha=alpha)
        out[name] = loss(td.clone())
    torch.testing.assert_close(out["zero"]["target_value"], out["stock"]["target_value"])
    assert out["penalised"]["target_value"] < out["stock"]["target_value"]
