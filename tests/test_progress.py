"""The training bar's ETA is that of the current phase, with the remaining validation passes added at their mean
length; an evaluation has a bar of its own; the console shows it all and no ``train.log`` is written."""
from __future__ import annotations

import pytest

from training.progress import EvaluationProgress, TrainingProgress


def _bar(**kw):
    return TrainingProgress(total=10_000, initial=0, desc="t", unit="step", every_eval=1_000, disable=True, **kw)


def test_the_eta_is_the_current_phase_rate_plus_the_validation_passes_left():
    bar = _bar()
    bar.update(8, 8, 1.0, "random actions")                      # the phase starts here
    bar.update(992, 1_000, 2.0, "random actions")                # 1000 steps/s while acting at random
    assert bar.eta_s(1_000, 2.0) is None                         # too young for a rate
    bar.update(1_008, 2_008, 3.0, "random actions")
    assert bar.eta_s(2_008, 3.0) == pytest.approx(7_992 / 1_000)   # no pass measured yet: none added
    bar.update(8, 2_016, 3.5, "updates")                          # the updates start: a new phase, a new rate
    assert bar.phase == "updates" and bar.start == (2_016, 3.5)
    bar.validated(100.0)                                          # a 100 s validation pass
    bar.update(400, 2_416, 7.5, "updates")                        # 400 steps in 4 s of training: 100 steps/s
    eta = bar.eta_s(2_416, 7.5)
    assert eta == pytest.approx(7_584 / 100 + 8 * 100.0)          # 8 passes left (3000, ..., 10000) at 100 s
    bar.close()


def test_the_rate_leaves_the_validation_time_out():
    """``wall_s`` is training wall-clock (validation excluded), so a long pass does not make the rate collapse."""
    bar = _bar()
    bar.update(100, 3_000, 28.0, "updates")
    before = bar.eta_s(3_100, 31.0)
    bar.validated(120.0)
    after = bar.eta_s(3_100, 31.0)
    assert after == pytest.approx(before + 7 * 120.0)             # only the passes left were added


def test_an_evaluation_bar_counts_its_batched_env_steps():
    bar = EvaluationProgress("validation pass at step 120", episodes=5, num_envs=2, max_steps=30, disable=False)
    assert bar.bar.total == 3 * 30                                # 3 rounds of 2 envs for 5 episodes
    bar.step()
    assert bar.bar.n == 1
    bar.close()
