"""The paper's LLM agent, its own top-level package: prompt and reply rules, the arena picture, chat backends
(OpenAI-compatible HTTP, a local SmolLM2 model, a deterministic fake), :class:`LLMPolicy` for
:func:`cellworld.trajectory.record_episodes`, and the entry point ``python -m llm_agent`` (:mod:`llm_agent.run`;
configs ``conf/llm_agent.yaml`` and ``conf/backend/``)."""
from .backends import ChatBackend, Completion, FakeBackend
from .factory import make_backend
from .policy import LLMPolicy
from .prompt import MAX_STEP, PAPER_PROMPT, TEXT_PROMPT, Move, ReplyError, apply_step_limit, parse_reply

__all__ = ["MAX_STEP", "PAPER_PROMPT", "TEXT_PROMPT", "ChatBackend", "Completion", "FakeBackend", "LLMPolicy", "Move",
           "ReplyError", "apply_step_limit", "make_backend", "parse_reply"]
