"""The README's "Use the parts in your own TorchRL agent" block, run exactly as printed: it collects episodes,
fills the TISB buffer, takes optimiser steps, updates DQN's target network after each, and its parts fit
(observation size with SMiRL, discrete cells, the buffer's per-episode ids)."""
import pathlib
import re

import torch

README = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_use_the_parts_snippet_runs_as_printed(monkeypatch):
    from torchrl.objectives import SoftUpdate

    start = README.index("Use the parts in your own TorchRL agent")
    code = re.search(r"```python\n(.*?)```", README[start:], re.S).group(1)
    scope: dict = {}
    steps, real_step = [], SoftUpdate.step
    monkeypatch.setattr(SoftUpdate, "step", lambda self: (steps.append(1), real_step(self))[1])
    torch.manual_seed(0)          # the snippet draws from the global generator (random actions, the buffer)
    exec(compile(code, "README.md", "exec"), scope)
    rb, qnet, loss = scope["rb"], scope["qnet"], scope["loss"]
    assert len(steps) == 10 and all(loss._has_update_associated.values())   # the target follows every update
    online = dict(loss.value_network_params.flatten_keys().items())
    target = dict(loss.target_value_network_params.flatten_keys().items())
    gap = sum((online[k] - target[k]).abs().sum() for k in online)
    real_step(scope["target"])                                                # and moves toward the online net
    after = sum((online[k] - loss.target_value_network_params.flatten_keys()[k]).abs().sum() for k in online)
    assert gap > 0 and abs(after - 0.995 * gap) < 1e-4 * gap
    assert scope["n_obs"] == 15 and scope["cells"].n == 295          # 10 observation fields + SMiRL's 5
    assert len(rb) > 0 and rb.sampler.slice_len == 1
    assert rb.sampler.last_negative_share == 0.5                      # the batch holds puffs: half of it
    batch = rb.sample()
    puffs = batch["next", "reward"] < -100                           # a puff (-1) x200, plus SMiRL's small bonus
    assert puffs.float().mean() == 0.5 and (batch["next", "reward"][~puffs] > -1).all()
    assert all(torch.isfinite(p).all() for p in loss.parameters())
    plain = batch.clone()                    # the stock TD(0) target of the same network bootstraps higher
    y_vp = loss.value_estimator.value_estimate(batch.clone())
    stock = scope["DQNLoss"](qnet, action_space=scope["cells"], double_dqn=True, delay_value=True)
    stock.make_value_estimator(gamma=0.99)
    stock.load_state_dict(loss.state_dict())
    y_td = stock.value_estimator.value_estimate(plain)
    assert (y_vp <= y_td + 1e-5).all() and (y_vp < y_td - 1e-6).any()
