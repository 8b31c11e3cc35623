"""The random draws of TD-MPC2's networks, recordable and replayable, so stacked members can share one update.

Every draw the world model and its loss make in an update goes through these four functions: a normal ε (the
policy prior), a permutation (two random Q heads), a uniform sample (sampled VP actions) and a dropout mask (the
Q heads, from torch's global generator, as ``F.dropout``). Outside the two modes below each is exactly the torch
call it replaces, so a single run draws what it always drew.

Stacked members (:mod:`training.agents.stacked_tdmpc2`) run M members' losses in one ``torch.func.vmap``, where a
draw from member m's own generator cannot be made (a draw inside ``vmap`` is one draw of the stacked shape). So:

* :func:`recording` runs a loss once on dummy draws and keeps the list of draws it asked for (kind, shape,
  generator): a draw's shape depends on the batch's shape only, never on values;
* before each stacked update, :meth:`Tape.draw` makes member m's draws from member m's generators, in that order
  (exactly the tensors a separate run of that member would draw);
* :func:`replaying` hands the drawn tensors ([M, ...], batched by ``vmap``) back, in order, to the calls inside.
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F

_mode: "Tape | _Replay | None" = None   # None: draw; a Tape: record dummies; a _Replay: hand out drawn tensors


class Tape:
    """The draws one call of a loss asks for: ``(kind, shape, generator, p)`` in call order."""

    def __init__(self):
        self.requests: list[tuple[str, tuple, torch.Generator | None, float]] = []

    def draw(self, generators: dict, device) -> list[torch.Tensor]:
        """This tape's draws made from another member's generators: ``generators`` maps each recorded generator to
        the member's own (the global generator, ``None``, is whatever torch's global state holds now: the caller
        swaps the member's in)."""
        out = []
        for kind, shape, gen, p in self.requests:
            g = generators[gen] if gen is not None else None
            if kind == "normal":
                out.append(torch.randn(shape, generator=g, device=device))
            elif kind == "permutation":
                out.append(torch.randperm(shape[0], generator=g, device=g.device if g is not None else None).to(device))
            elif kind == "uniform":
                out.append(torch.rand(shape, generator=g, device=device))
            else:   # dropout: F.dropout's mask, bernoulli(1 - p) / (1 - p) of the global generator
                out.append(torch.empty(shape, device=device).bernoulli_(1 - p).div_(1 - p))
        return out


class _Replay:
    def __init__(self, tensors):
        self.tensors = list(tensors)
        self.i = 0

    def next(self) -> torch.Tensor:
        if self.i >= len(self.tensors):
            raise RuntimeError("a stacked update asked for more random draws than its tape recorded")
        self.i += 1
        return self.tensors[self.i - 1]


@contextlib.contextmanager
def recording():
    """Record the draws made inside (each returns a dummy of the right shape); yields the :class:`Tape`."""
    global _mode
    tape, saved = Tape(), _mode
    _mode = tape
    try:
        yield tape
    finally:
        _mode = saved


@contextlib.contextmanager
def replaying(tensors):
    """Inside, each draw returns the next of ``tensors`` (a dropout multiplies by it); all must be used."""
    global _mode
    replay, saved = _Replay(tensors), _mode
    _mode = replay
    try:
        yield
    finally:
        _mode = saved
    if replay.i != len(replay.tensors):
        raise RuntimeError(f"a stacked update used {replay.i} of its {len(replay.tensors)} recorded random draws")


def normal(shape, generator: torch.Generator | None, device=None, dtype=None) -> torch.Tensor:
    """``torch.randn(shape, generator=generator)``."""
    if _mode is None:
        return torch.randn(shape, generator=generator, device=device, dtype=dtype)
    if isinstance(_mode, Tape):
        _mode.requests.append(("normal", tuple(shape), generator, 0.0))
        return torch.zeros(shape, device=device, dtype=dtype)
    return _mode.next().to(dtype)


def permutation(n: int, generator: torch.Generator | None, device=None) -> torch.Tensor:
    """``torch.randperm(n, generator=generator)`` on the generator's device, then moved to ``device``."""
    if _mode is None:
        gdev = generator.device if generator is not None else None
        return torch.randperm(n, generator=generator, device=gdev).to(device)
    if isinstance(_mode, Tape):
        _mode.requests.append(("permutation", (int(n),), generator, 0.0))
        return torch.arange(n, device=device)
    return _mode.next()


def uniform(shape, generator: torch.Generator | None, device=None) -> torch.Tensor:
    """``torch.rand(shape, generator=generator)``."""
    if _mode is None:
        return torch.rand(shape, generator=generator, device=device)
    if isinstance(_mode, Tape):
        _mode.requests.append(("uniform", tuple(shape), generator, 0.0))
        return torch.zeros(shape, device=device)
    return _mode.next()


def dropout(x: torch.Tensor, p: float) -> torch.Tensor:
    """``F.dropout(x, p, training=True)`` (torch's global generator)."""
    if _mode is None:
        return F.dropout(x, p, training=True)
    if isinstance(_mode, Tape):
        _mode.requests.append(("dropout", tuple(x.shape), None, float(p)))
        return x
    return x * _mode.next()
