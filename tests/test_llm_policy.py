"""LLMPolicy with the deterministic fake backend: messages, step rule, retries, fallback, rollouts."""
import json

import pytest
import torch

from cellworld import BotEvadeEnv
from cellworld.trajectory import record_episodes
from llm_agent import FakeBackend, LLMPolicy, make_backend
from llm_agent.prompt import PAPER_PROMPT, TEXT_PROMPT

torch.set_num_threads(1)
GOOD = json.dumps({"move": [{"x": 0.15, "y": 0.5}], "thoughts": "towards the goal"})
FAR = json.dumps({"move": [{"x": 0.9, "y": 0.5}], "thoughts": "all the way"})


@pytest.fixture(scope="module")
def env():
    return BotEvadeEnv(num_envs=2, max_steps=6)


def test_fake_backend_is_deterministic_and_moves_towards_the_goal(env):
    a, b = FakeBackend(seed=3), FakeBackend(seed=3)
    pa, pb = LLMPolicy(a, env.world), LLMPolicy(b, env.world)
    ta = record_episodes(env, pa, 2, seed=1, source="llm")
    tb = record_episodes(env, pb, 2, seed=1, source="llm")
    assert torch.equal(ta["action"], tb["action"]) and torch.equal(ta["prey_pose"], tb["prey_pose"])
    first = pa.records[0]
    assert first["action"][0] > first["prey_x"] and first["action"][2] == 0.0
    assert not any(r["fallback"] for r in pa.records) and pa.stats()["parse_failure_rate"] == 0.0
    assert pa.stats()["paper_format_share"] == 1.0


def test_text_messages_follow_the_paper_with_the_last_move_fed_back(env):
    backend = FakeBackend(replies=[GOOD])
    policy = LLMPolicy(backend, env.world, keep_messages=True)
    record_episodes(env, policy, 2, seed=0, source="llm")
    m0, m1 = policy.records[0]["messages"], policy.records[2]["messages"]  # env 0, steps 0 and 1
    assert [m["role"] for m in m0] == ["system", "user"] and m0[0]["content"].startswith(TEXT_PROMPT)
    assert "Map: the obstacles" in m0[0]["content"] and "Map" not in m0[1]["content"]
    assert "You are at (x=0.050, y=0.500)" in m0[1]["content"]
    assert [m["role"] for m in m1] == ["system", "system", "user"]
    assert m1[1]["content"] == 'Your last action was: [{"x": 0.15, "y": 0.5}]'
    assert policy.records[2]["step"] == 1 and policy.records[2]["env_index"] == 0


def test_vision_messages_carry_the_picture_only(env):
    policy = LLMPolicy(FakeBackend(replies=[GOOD], vision=True), env.world, keep_messages=True, image_size=256)
    td = env.reset()
    td.set("is_init", torch.ones(2, 1, dtype=torch.bool))
    policy(td)
    msgs = policy.records[0]["messages"]
    assert msgs[0]["content"] == PAPER_PROMPT
    (part,) = msgs[1]["content"]
    assert part["type"] == "image_url" and part["image_url"]["url"].startswith("data:image/png;base64,")
    assert part["image_url"]["detail"] == "low"


def test_over_long_move_is_clipped_onto_the_step_circle(env):
    policy = LLMPolicy(FakeBackend(replies=[FAR]), env.world)
    td = env.reset()
    td.set("is_init", torch.ones(2, 1, dtype=torch.bool))
    act = policy(td).get("action")
    prey = td.get("prey_pose")[:, :2]
    assert act.shape == (2, 3) and act.dtype == torch.float32
    assert torch.allclose((act[:, :2] - prey).norm(dim=-1), torch.full((2,), 0.2), atol=1e-5)
    assert policy.records[0]["clipped"] and policy.records[0]["requested_step"] > 0.8


def test_malformed_reply_is_retried_with_a_correction_request(env):
    backend = FakeBackend(replies=["I go right", GOOD])
    policy = LLMPolicy(backend, env.world, max_retries=2, keep_messages=True)
    rec = policy.decide((0.05, 0.5), (0.0, 0.0), False, None, True)
    assert rec["attempts"] == 2 and not rec["fallback"] and rec["action"] == pytest.approx((0.15, 0.5, 0.0))
    assert len(rec["errors"]) == 1 and "no JSON object" in rec["errors"][0]
    roles = [m["role"] for m in rec["messages"]]
    assert roles == ["system", "user", "assistant", "user"] and rec["messages"][2]["content"] == "I go right"
    assert "could not be used" in rec["messages"][3]["content"]


def test_reject_rule_retries_too_long_moves(env):
    policy = LLMPolicy(FakeBackend(replies=[FAR, GOOD]), env.world, step_rule="reject")
    rec = policy.decide((0.05, 0.5), None, False, None, True)
    assert rec["attempts"] == 2 and "L2 length" in rec["errors"][0] and not rec["clipped"]


def test_exhausted_retry_budget_falls_back_to_staying_in_place(env):
    backend = FakeBackend(replies=["nope"])
    policy = LLMPolicy(backend, env.world, max_retries=1, keep_messages=True)
    record_episodes(env, policy, 2, seed=0, source="llm")
    assert backend.calls == 2 * len(policy.records)  # 1 + max_retries attempts per step, no more
    assert all(r["fallback"] and r["attempts"] == 2 for r in policy.records)
    assert all(r["action"] == (r["prey_x"], r["prey_y"], 1.0) for r in policy.records)  # wait at the prey
    later = next(r for r in policy.records if r["step"] > 0)
    assert "none" in later["messages"][1]["content"]
    s = policy.stats()
    assert s["parse_failure_rate"] == 1.0 and s["fallback_rate"] == 1.0


def test_zero_retries_means_one_attempt(env):
    backend = FakeBackend(replies=["nope"])
    rec = LLMPolicy(backend, env.world, max_retries=0).decide((0.05, 0.5), None, False, None, True)
    assert backend.calls == 1 and rec["fallback"]


def test_records_track_episodes_per_env():
    env = BotEvadeEnv(num_envs=1, max_steps=3)
    policy = LLMPolicy(FakeBackend(replies=[json.dumps({"move": [{"x": 0.05, "y": 0.6}]})]), env.world)
    traj = record_episodes(env, policy, 2, seed=0, source="llm")
    assert traj.length.tolist() == [3, 3]
    assert [(r["episode"], r["step"]) for r in policy.records] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    assert [r["call"] for r in policy.records] == list(range(6))


@pytest.mark.parametrize("kwargs, message", [
    ({"step_rule": "bounce"}, "step_rule"), ({"max_retries": -1}, "max_retries"), ({"max_step": 0}, "max_step")])
def test_bad_options_raise(env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        LLMPolicy(FakeBackend(), env.world, **kwargs)


def test_pictures_for_a_text_only_backend_are_refused(env):
    with pytest.raises(ValueError, match="takes no images"):
        LLMPolicy(FakeBackend(vision=False), env.world, vision=True)


def test_make_backend_builds_the_target_and_rejects_unknown_ones():
    fake = make_backend({"_target_": "llm_agent.backends.FakeBackend", "seed": 1, "step": 0.1})
    assert isinstance(fake, FakeBackend) and fake.step == 0.1
    with pytest.raises(ValueError, match="needs a _target_"):
        make_backend({"step": 0.1})
    for undeclared in ("llm_agent.nowhere.GPT5Backend", "llm_agent.backends.Completion"):  # the allow-list first
        with pytest.raises(ValueError, match="is not a class this project's config tree declares for backend"):
            make_backend({"_target_": undeclared})
    with pytest.raises(ValueError, match="non-empty"):
        FakeBackend(replies=[])
