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
import pathlib
import re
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


#: how to pass the key, in every refusal
HOW = (f"pass the key in the environment only: export {DEFAULT_KEY_ENV}=<key> (or export MY_VAR=<key> and "
       f"backend.api_key_env=MY_VAR)")
#: an environment variable's name as ``backend.api_key_env`` takes it (capitals, digits, _): a key is not one
ENV_NAME = re.compile(r"[A-Z_][A-Z0-9_]{0,63}")
#: names of environment variables that hold secrets (``hydra.job.env_set`` of them is refused)
_SECRET_NAME = re.compile(r"KEY|TOKEN|SECRET|PASSWORD|PASSWD|CREDENTIAL", re.IGNORECASE)
#: ``name: value`` / ``name=value`` entries inside a value (``backend={kind:openai,api_key:...}``)
_ENTRY = re.compile(r"([A-Za-z0-9_\-]+)\s*[:=]\s*('[^']*'|\"[^\"]*\"|[^,}\]\s]*)")


def _is_key_name(name: str) -> bool:
    """Whether ``name`` spells an API key option: api_key, apikey, API_KEY, Api-Key, openai_api_key, ..."""
    return "apikey" in re.sub(r"[^a-z]", "", name.lower())


def key_problem(arg: str) -> str | None:
    """Why command-line argument ``arg`` would put an API key where Hydra writes or prints it (``.hydra/*.yaml``,
    ``multirun.yaml``, its log and error lines), or None. The message never holds the argument's value.

    Refused: an option spelled as an API key (``backend.api_key``, ``+backend.apikey``, ``+backend.API_KEY``, as a
    key or inside a value such as ``backend={kind:openai,api_key:...}``); ``backend.api_key_env`` given something
    that is not a variable name (the key pasted in its place); ``hydra.job.env_set`` of a variable whose name says
    it holds a secret (``+hydra.job.env_set.OPENAI_API_KEY=...``); any argument holding the value of
    ``$OPENAI_API_KEY`` or of the variable that ``backend.api_key_env`` names; ``${oc.env:...}`` of such a
    variable."""
    key, _, value = arg.partition("=")
    key = key.lstrip("+~")
    name = key.rsplit(".", 1)[-1].rsplit("/", 1)[-1]
    if key.startswith("hydra.job.env_set"):
        names = [name] if key != "hydra.job.env_set" else [n for n, _ in _ENTRY.findall(value)]
        bad = [n for n in names if _SECRET_NAME.search(n) or _is_key_name(n)]
        if bad or key == "hydra.job.env_set" and not names:
            return (f"{key}: Hydra writes the variables it sets into .hydra/hydra.yaml and multirun.yaml in plain "
                    f"text; {HOW}")
    for var in re.findall(r"oc\.env\s*:\s*'?\"?([A-Za-z0-9_]+)", arg):
        if _SECRET_NAME.search(var) or var in (DEFAULT_KEY_ENV,):
            return (f"{key}: an interpolation of ${var} would put a secret into the config, its logs and files; "
                    f"{HOW}")
    for n, v in [(name, value), *_ENTRY.findall(value)]:
        if not _is_key_name(n):
            continue
        if re.sub(r"[^a-z]", "", n.lower()).endswith("apikeyenv"):
            if not ENV_NAME.fullmatch(v.strip("'\"")):
                return (f"{key}: backend.api_key_env takes the name of the environment variable that holds the key "
                        f"(capitals, digits and _, e.g. {DEFAULT_KEY_ENV}), not the key itself; {HOW}")
            continue
        return (f"{key}: an API key is not taken on the command line or in a config (Hydra writes overrides into "
                f".hydra/overrides.yaml and prints them in its console and log lines); {HOW}")
    return None


def key_argument_problems(argv, env=None) -> list[str]:
    """:func:`key_problem` of each argument, and any argument holding the key's value itself (the value of
    ``$OPENAI_API_KEY`` or of the variable a ``backend.api_key_env=NAME`` argument names, 8 characters or more)."""
    env = os.environ if env is None else env
    names = {DEFAULT_KEY_ENV}
    for arg in argv:
        key, _, value = arg.partition("=")
        if key.lstrip("+~").endswith("api_key_env") and ENV_NAME.fullmatch(value.strip("'\"")):
            names.add(value.strip("'\""))
    keys = {n: env[n] for n in sorted(names) if len(env.get(n) or "") >= 8}
    problems = []
    for arg in argv:
        why = key_problem(arg)
        held = [n for n, k in keys.items() if k in arg or any(f in arg for f in Scrubber([k]).forms)]
        if why is None and held:
            why = (f"{arg.partition('=')[0].lstrip('+~')}: the argument holds the value of ${held[0]} (the API "
                   f"key); Hydra would write it into .hydra/overrides.yaml. The key is read from the environment "
                   f"only: {HOW}")
        if why:
            problems.append(why)
    return problems


def refuse_key_on_command_line(argv=None) -> None:
    """Exit (code 2) with one ``error:`` line if an argument would give Hydra an API key (:func:`key_problem`):
    Hydra writes the overrides into the run directory and prints them in its logs."""
    problems = key_argument_problems(sys.argv[1:] if argv is None else argv)
    if problems:
        print(f"error: {problems[0]}", file=sys.stderr)
        sys.exit(2)


def check_config_keys(cfg, where: str = "the config") -> None:
    """Refuse (``ValueError``) a composed config that holds an API key option (any spelling of ``api_key`` but
    ``api_key_env``) or an ``api_key_env`` that is not a variable name, naming the key, never its value: the app
    would pass it on to the run directory's files."""
    stack = [((), cfg)]
    while stack:
        path, node = stack.pop()
        if not isinstance(node, dict):
            continue
        for k, v in node.items():
            here = (*path, str(k))
            if _is_key_name(str(k)):
                dotted = ".".join(here)
                if re.sub(r"[^a-z]", "", str(k).lower()) != "apikeyenv":
                    raise ValueError(f"{where}: {dotted} holds an API key; {HOW}")
                if not (isinstance(v, str) and ENV_NAME.fullmatch(v)):
                    raise ValueError(f"{where}: {dotted} takes the name of the environment variable that holds "
                                     f"the key (capitals, digits and _), not the key itself; {HOW}")
            stack.append((here, v))


#: suffixes of the text files a run writes (masked in place); any other file holding the key is removed
TEXT_SUFFIXES = (".csv", ".json", ".yaml", ".yml", ".log", ".txt", ".md", ".html", ".tmp")


def scrub_files(paths, scrub: Scrubber) -> list[str]:
    """Look for the key in every regular file under ``paths`` (files or folders; links are not followed) before
    the run ends: a text file holding it (:data:`TEXT_SUFFIXES`) is rewritten with the key masked, any other file
    is removed (its bytes cannot be masked without breaking it). Returns one line per file changed."""
    forms = [f.encode() for f in scrub.forms]
    if not forms:
        return []
    files = []
    for p in map(pathlib.Path, paths):
        if p.is_symlink() or not p.exists():
            continue
        files += [p] if p.is_file() else [q for q in sorted(p.rglob("*")) if q.is_file() and not q.is_symlink()]
    changed = []
    for f in files:
        data = f.read_bytes()
        if not any(k in data for k in forms):
            continue
        if f.suffix in TEXT_SUFFIXES:
            f.write_text(scrub(data.decode("utf-8", errors="replace")))
            changed.append(f"{f}: held the API key; masked")
        else:
            f.unlink()
            changed.append(f"{f}: held the API key; removed")
    return changed
