"""Console output that cannot stop a run: stdout and stderr whose write failures are ignored.

Under ``python -m training.train 2>&1 | tee log`` a Ctrl-C reaches ``tee`` too, and the next write to the closed
pipe raises ``BrokenPipeError``; on a closed terminal a write raises ``OSError`` (EIO). Either, raised from the
progress bar or a print between the signal and the checkpoint, used to end the run with no checkpoint and no
message. :func:`tolerate_closed_output` wraps both streams so that the first failed write sends that stream to
``/dev/null`` (its file descriptor too, so neither the interpreter's flush at exit nor a C library's write fails
later) and the run goes on; what was written stays in ``train.csv`` / ``eval.csv`` and the run directory.
"""
from __future__ import annotations

import os
import signal
import sys

#: Ctrl-C, ``kill``, a closed terminal: the run checkpoints and exits with 128 + the signal
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


class TolerantStream:
    """A text stream whose ``write`` / ``flush`` failures (``OSError``, ``ValueError`` on a closed file) divert
    it to ``/dev/null`` instead of raising; everything else is the wrapped stream's."""

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except (OSError, ValueError):
            self._divert()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except (OSError, ValueError):
            self._divert()

    def _divert(self) -> None:
        if self.broken:
            return
        self.broken = True
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())   # later writes and the flush at exit reach /dev/null
            os.close(null)
            self._stream.flush()                     # drop what the failed write left in the buffer
        except (OSError, ValueError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def tolerate_closed_output() -> None:
    """Wrap ``sys.stdout`` and ``sys.stderr`` in :class:`TolerantStream` (once; before anything keeps a reference
    to them, e.g. a logging handler or a progress bar)."""
    for name in ("stdout", "stderr"):
        stream = getattr(sys, name)
        if stream is not None and not isinstance(stream, TolerantStream):
            setattr(sys, name, TolerantStream(stream))


def say(message: str) -> None:
    """``message`` on stderr; where stderr's reader is gone (``| tee`` killed by the same Ctrl-C), on the
    controlling terminal instead, if there is one (else it is lost: the run directory was printed at the start)."""
    print(message, file=sys.stderr, flush=True)
    if getattr(sys.stderr, "broken", False):
        try:
            with open("/dev/tty", "w") as tty:
                tty.write(message + "\n")
        except OSError:
            pass
