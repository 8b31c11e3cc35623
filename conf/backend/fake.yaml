# Deterministic stand-in: steps of `step` towards the goal with a seeded random turn (or cycles `replies`).
# Options and defaults: the signature of llm_agent.backends.FakeBackend (step 0.15, jitter_deg 30, seed 0, text scene).
_target_: llm_agent.backends.FakeBackend
