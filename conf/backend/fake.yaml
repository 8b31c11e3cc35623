# Deterministic stand-in: steps of `step` towards the goal with a seeded random turn (or cycles `replies`).
_target_: llm_agent.backends.FakeBackend
kind: fake
step: 0.15
jitter_deg: 30.0
seed: 0
vision: false
replies: null
