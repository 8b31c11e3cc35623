"""The API key never leaves: one scrubber for every text the LLM app writes or prints, and the key's only source.

An endpoint may echo the ``Authorization`` header back (in its answer, an error body, a redirect), and the reply
text travels on into ``steps.csv``, the log, the console and the captions of ``llm_view.gif``. :class:`Scrubber`
replaces the key (and its JSON- and URL-escaped forms) with ``***`` in strings and nested containers; the app
passes every row, summary, log record and console line through one instance, and the OpenAI client scrubs its
replies and errors with it too.

The key is read from the environment only (:func:`api_key_from_env`: ``OPENAI_API_KEY``, or the variable that
``backend.api_key_env`` names). On the command line Hydra would print it (every multirun launch, every error),
so :func:`refuse_key_on_command_line` stops a ``backend.api_key=...`` launch before Hydra sees it.
"""
from __future__ import annotations

import json
import logging
import os
import sys
import traceback
import urllib.parse

MASK = "***"
DEFAULT_KEY_ENV = "OPENAI_API_KEY"


def api_key_from_env(name: str | None = None) -> str | None:
    """The API key in environment variable ``name`` (default ``OPENAI_API_KEY``); None if unset or empty."""
    return os.environ.get(name or DEFAULT_KEY_ENV) or None


class Scrubber:
    """``scrub(value)``: ``value`` with every secret replaced by ``***`` (strings; dicts, lists and tuples are
    scrubbed item by item; other values are returned as they are)."""

    def __init__(self, secrets=()):
        forms = set()
        for s in secrets:
            if s:
                forms |= {s, json.dumps(s)[1:-1], urllib.parse.quote(s, safe=""), urllib.parse.quote_plus(s)}
        self.forms = sorted(forms, key=len, reverse=True)  # longest first: no partial form is left behind

    @classmethod
    def from_env(cls, *names: str | None) -> "Scrubber":
        """A scrubber of the keys in the environment variables ``names`` (and ``OPENAI_API_KEY``)."""
        return cls([api_key_from_env(n) for n in (*names, DEFAULT_KEY_ENV)])

    def __call__(self, value):
        if isinstance(value, str):
            for f in self.forms:
                value = value.replace(f, MASK)
            return value
        if isinstance(value, dict):
            return {k: self(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return type(value)(self(v) for v in value)
        return value

    def log_filter(self) -> logging.Filter:
        """A filter that scrubs a record's message, arguments and traceback (add it to the handlers)."""
        scrub = self

        class _Filter(logging.Filter):
            def filter(self, record: logging.LogRecord) -> bool:
                text = record.getMessage()
                if record.exc_info:
                    text += "\n" + "".join(traceback.format_exception(*record.exc_info)).rstrip()
                    record.exc_info, record.exc_text = None, None
                record.msg, record.args = scrub(text), None
                return True
        return _Filter()

    def install(self, logger: logging.Logger | None = None) -> None:
        """Scrub every record that reaches the handlers of ``logger`` (default: the root logger's, where Hydra's
        console and ``run.log`` handlers are)."""
        f = self.log_filter()
        for h in (logger or logging.getLogger()).handlers:
            h.addFilter(f)


def refuse_key_on_command_line(argv=None) -> None:
    """Exit (code 2) with one line if an argument sets ``backend.api_key``: Hydra prints overrides in its logs."""
    for arg in (sys.argv[1:] if argv is None else argv):
        key = arg.split("=", 1)[0].lstrip("+~")
        if key == "api_key" or key.endswith(".api_key"):
            print(f"error: {key} is not taken on the command line (Hydra would print it in its console and log "
                  f"lines); set {DEFAULT_KEY_ENV}, or name another variable with backend.api_key_env=<VARIABLE>",
                  file=sys.stderr)
            sys.exit(2)
