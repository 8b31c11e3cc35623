"""``make_backend``: an LLM chat backend from a ``conf/backend/*.yaml`` node.

Each node names its backend class in ``_target_`` and is built with ``hydra.utils.instantiate``; the class's
signature is the node's schema (derived by the scan of ``conf/`` that types every node, registered by the app,
:mod:`llm_agent.run`). Kept apart from :mod:`llm_agent.backends` (the interface the concrete backends import), so
no import runs in a circle; transformers is imported only when the local backend is built.
"""
from __future__ import annotations

import inspect

from hydra.utils import get_class, instantiate

from training.targets import check_targets

from .backends import ChatBackend

#: keys of an earlier layout of the backend nodes, left out when a stored or hand-written node carries them:
#: ``kind``, the label of the files before their class typed them (``kind: fake``)
OLD_LAYOUT = ("kind",)


def make_backend(cfg: dict, device="cpu") -> ChatBackend:
    """The :class:`ChatBackend` that ``cfg["_target_"]`` names, built with the node's options (a node of the
    earlier layout builds too: :data:`OLD_LAYOUT`); a backend whose constructor takes ``device`` (one that runs a
    model in process) gets ``device``.

    Raises:
        ValueError: no ``_target_``, or one that is not a :class:`ChatBackend`."""
    options = {k: v for k, v in dict(cfg).items() if k not in OLD_LAYOUT}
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
