"""``make_backend``: an LLM chat backend from a ``conf/backend/*.yaml`` node, and the schemas of that group.

Each node names its backend class in ``_target_`` and is built with ``hydra.utils.instantiate``; ``kind`` is a
label (run names, outputs). The schemas sit beside the backends (:class:`~llm_agent.backends.FakeBackendConfig`,
:class:`~llm_agent.openai_client.OpenAIBackendConfig`, :class:`~llm_agent.local.LocalBackendConfig`) and are
registered by the app, :mod:`llm_agent.run`. Kept apart from :mod:`llm_agent.backends` (the interface the concrete
backends import), so no import runs in a circle; transformers is imported only when the local backend is built.
"""
from __future__ import annotations

import inspect

from hydra.utils import get_class, instantiate

from training.targets import check_targets

from .backends import ChatBackend, FakeBackendConfig
from .local import LocalBackendConfig
from .openai_client import OpenAIBackendConfig

#: (group, option) → schema of ``conf/backend/<option>.yaml``
SCHEMAS = {
    ("backend", "fake"): FakeBackendConfig,
    ("backend", "openai"): OpenAIBackendConfig,
    ("backend", "local"): LocalBackendConfig,
}


def make_backend(cfg: dict, device="cpu") -> ChatBackend:
    """The :class:`ChatBackend` that ``cfg["_target_"]`` names, built with the node's options (less the ``kind``
    label); a backend whose constructor takes ``device`` (one that runs a model in process) gets ``device``.

    Raises:
        ValueError: no ``_target_``, or one that is not a :class:`ChatBackend`."""
    options = {k: v for k, v in dict(cfg).items() if k != "kind"}
    target = options.get("_target_")
    if not target:
        raise ValueError(f"an LLM backend config needs a _target_ (a ChatBackend class, see conf/backend/*.yaml), "
                         f"got keys {sorted(options)}")
    check_targets(options, "backend", "the backend config")  # a class this project declares, before any import
    try:
        cls = get_class(target)
    except (ImportError, ValueError) as e:
        raise ValueError(f"unknown LLM backend _target_ {target!r}: {e}") from e
    if not (isinstance(cls, type) and issubclass(cls, ChatBackend)):
        raise ValueError(f"LLM backend _target_ {target!r} is not a ChatBackend class")
    run = {"device": device} if "device" in inspect.signature(cls).parameters else {}
    return instantiate(options, _convert_="all", _partial_=True)(**run)
