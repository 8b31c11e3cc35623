"""The paper's LLM agent: prompt and reply rules, the arena picture, chat backends (OpenAI-compatible HTTP, a
local SmolLM2 model, a deterministic fake) and :class:`LLMPolicy` for :func:`cellworld.trajectory.record_episodes`."""
from .backends import ChatBackend, Completion, FakeBackend
from .factory import make_backend
from .policy import LLMPolicy
from .prompt import MAX_STEP, PAPER_PROMPT, TEXT_PROMPT, Move, ReplyError, apply_step_limit, parse_reply

__all__ = ["MAX_STEP", "PAPER_PROMPT", "TEXT_PROMPT", "ChatBackend", "Completion", "FakeBackend", "LLMPolicy", "Move",
           "ReplyError", "apply_step_limit", "make_backend", "parse_reply"]
