"""``make_backend``: an LLM chat backend from a config dict (``conf/backend/*.yaml``).

Kept apart from :mod:`llm_agent.backends` (the interface the concrete backends import), so no import runs in a
circle; the HTTP and local backends are imported only when chosen.
"""
from __future__ import annotations

from .backends import ChatBackend, FakeBackend

BACKENDS = ("fake", "openai", "local")


def make_backend(cfg: dict, device="cpu") -> ChatBackend:
    """A backend from a config dict with ``kind`` in :data:`BACKENDS` and that backend's keyword options
    (see ``conf/backend/*.yaml``)."""
    cfg = dict(cfg)
    kind = cfg.pop("kind", None)
    if kind == "fake":
        return FakeBackend(**cfg)
    if kind == "openai":
        from .openai_client import OpenAIBackend  # noqa: PLC0415 (optional)
        return OpenAIBackend(**cfg)
    if kind == "local":
        from .local import TransformersBackend  # noqa: PLC0415 (needs the llm extra)
        return TransformersBackend(device=device, **cfg)
    raise ValueError(f"unknown LLM backend kind {kind!r}: choose one of {list(BACKENDS)}")
