"""Bad env options and actions are refused with a clear error; a finished env earns nothing more until reset."""
import dataclasses
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from cellworld import BotEvadeEnv
from cellworld.config import BotEvadeConfig
from cellworld.gym_env import BotEvadeGymEnv

torch.set_num_threads(1)
FIELDS = {f.name: f.type for f in dataclasses.fields(BotEvadeConfig)}


@pytest.mark.parametrize("option, value", [
    ("max_steps", 2.5), ("max_steps", True), ("max_steps", "10"), ("max_steps", 0), ("max_steps", 2 ** 40),
    ("reward_goal", math.nan), ("reward_puff", -math.inf), ("prey_speed", math.inf), ("cooldown_s", -1.0),
    ("substeps", 10.0), ("predator", 1), ("wait_action", "yes"), ("goal_radius", "0.1"), ("fov_deg", 0),
    ("world", None),
])
def test_bad_option_is_refused(option, value):
    with pytest.raises((ValueError, TypeError), match=option):
        BotEvadeConfig(**{option: value})


def test_numpy_numbers_are_accepted():
    cfg = BotEvadeConfig(max_steps=np.int64(7), reward_goal=np.float32(2.0))
    assert cfg.max_steps == 7


_ANY = (st.none() | st.booleans() | st.integers(-10, 10 ** 12) | st.floats(allow_nan=True, allow_infinity=True)
        | st.text(max_size=5) | st.sampled_from(["drift", "terminate", "discrete", "c", "torch", "exact"]))


@settings(max_examples=60, deadline=None)
@given(option=st.sampled_from(sorted(FIELDS)), value=_ANY)
def test_fuzz_config_accepts_only_well_typed_values(option, value):
    try:
        cfg = BotEvadeConfig(**{option: value})
    except (ValueError, TypeError) as e:
        assert option in str(e)
        return
    kind = FIELDS[option]
    got = getattr(cfg, option)
    if kind == "int":
        assert type(got) is int and got >= 1
    elif kind == "float":
        assert not isinstance(got, bool) and math.isfinite(got)
    elif kind == "bool":
        assert isinstance(got, bool)


@pytest.mark.parametrize("backend", ["torch", "auto"])
def test_integer_max_steps_ends_at_the_same_step_in_every_engine(backend):
    env = BotEvadeEnv(num_envs=1, max_steps=3, backend=backend)
    env.reset()
    stay = TensorDict(action=torch.tensor([[0.05, 0.5, 1.0]]), batch_size=[1])
    dones = [bool(env.step(stay.clone())["next", "done"]) for _ in range(3)]
    assert dones == [False, False, True]


@pytest.mark.parametrize("backend", ["torch", "auto"])
def test_stepping_a_finished_env_pays_nothing_more(backend):
    env = BotEvadeEnv(num_envs=1, max_steps=60, backend=backend, predator=False)
    env.reset()
    go = TensorDict(action=torch.tensor([[1.0, 0.5, 0.0]]), batch_size=[1])
    for _ in range(60):
        nxt = env.step(go.clone())["next"]
        if bool(nxt["done"]):
            break
    assert bool(nxt["terminated"]) and float(nxt["reward"]) == 1.0
    for _ in range(3):  # no reset: done stays, no more goal reward
        again = env.step(go.clone())["next"]
        assert bool(again["done"]) and float(again["reward"]) == 0.0
    env.reset()
    assert float(env.step(go.clone())["next", "reward"]) == 0.0 and not bool(env.step(go.clone())["next", "done"])


@pytest.mark.parametrize("action", [3.7, True, "3", math.nan, [1, 2], np.array([2.5])])
def test_gym_discrete_action_must_be_one_integer(action):
    env = BotEvadeGymEnv(action="discrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="integer free-cell index"):
        env.step(action)
    env.step(3)
    env.step(np.int64(4))
    env.step(5.0)  # an integral float is the same cell


@settings(max_examples=40, deadline=None)
@given(action=st.one_of(st.integers(-5, 400), st.floats(allow_nan=True, allow_infinity=True, width=32)))
def test_fuzz_gym_discrete_actions(action):
    env = _GYM
    env.reset(seed=0)
    valid = isinstance(action, int) and 0 <= action < 295 or (
        isinstance(action, float) and math.isfinite(action) and action.is_integer() and 0 <= action < 295)
    if valid:
        env.step(action)
    else:
        with pytest.raises(ValueError, match="integer free-cell index|must be in"):
            env.step(action)


_GYM = BotEvadeGymEnv(action="discrete", max_steps=5)


_ENV = {b: BotEvadeEnv(num_envs=2, max_steps=4, backend=b) for b in ("torch", "auto")}


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=6, max_size=6),
       backend=st.sampled_from(["torch", "auto"]))
def test_fuzz_continuous_actions(values, backend):
    """Any float action batch either steps (all values in [0, 1]) or raises ValueError; the state stays finite."""
    env = _ENV[backend]
    env.reset()
    action = torch.tensor(values, dtype=torch.float32).reshape(2, 3)
    if bool(((action >= 0) & (action <= 1)).all()):
        nxt = env.step(TensorDict(action=action, batch_size=[2]))["next"]
        assert bool(torch.isfinite(nxt["observation"]).all())
    else:
        with pytest.raises(ValueError, match="NaN|must lie in"):
            env.step(TensorDict(action=action, batch_size=[2]))


def test_a_foreign_cellworld_package_is_named_in_a_warning(monkeypatch):
    """The lab's PyPI 'cellworld' shares our import name: importing ours in its presence warns with what to do."""
    import importlib.metadata

    from cellworld import _name_clash

    class LabDist:
        metadata = {"Name": "cellworld"}
        files = ["cellworld/__init__.py"]

        def read_text(self, name):
            return "cellworld\n" if name == "top_level.txt" else None

    def fake(name):
        if name == "cellworld":
            return LabDist()
        raise importlib.metadata.PackageNotFoundError(name)
    monkeypatch.setattr(importlib.metadata, "distribution", fake)
    assert _name_clash.foreign_distributions() == ["cellworld"]
    with pytest.warns(RuntimeWarning, match="pip uninstall cellworld"):
        _name_clash.warn_if_shadowed()
    monkeypatch.undo()
    assert _name_clash.foreign_distributions() == []


@pytest.mark.parametrize("name, value", [("prey_turn_speed", 1e300), ("reward_puff", -1e308), ("prey_speed", 1e7),
                                         ("capture_radius", 2e6), ("wait_jitter", float("inf"))])
def test_finite_but_huge_options_are_refused_naming_the_key(name, value):
    """Values the float32 arena arithmetic would turn into inf and NaN observations or returns."""
    with pytest.raises(ValueError, match=rf"BotEvadeConfig\.{name} must be a finite number of magnitude at most 1e"):
        BotEvadeConfig(**{name: value})
    BotEvadeConfig(reward_puff=-1e6, prey_turn_speed=1e6)           # the bound itself is accepted
