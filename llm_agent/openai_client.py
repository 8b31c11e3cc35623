"""``OpenAIBackend``: a minimal client of any OpenAI-compatible ``/chat/completions`` endpoint (stdlib only).

It POSTs ``{"model", "messages", "response_format": {"type": "json_object"}, "temperature", "max_tokens", "seed"}``
to ``<base_url>/chat/completions`` with ``Authorization: Bearer <api_key>`` and reads ``choices[0].message.content``
and ``usage``. Configuration: arguments first, else the environment variables ``OPENAI_BASE_URL``,
``OPENAI_API_KEY`` (or the variable ``api_key_env`` names) and ``OPENAI_MODEL``; the base URL defaults to
``https://api.openai.com/v1``. The app's config never holds the key (:mod:`llm_agent.scrub`). A key is
required except for loopback endpoints (127.0.0.1 / localhost / ::1, e.g. ``python -m llm_agent.server``).
Transient failures (connection errors, timeouts, HTTP 408/409/429/5xx, a body that is not a chat completion) are
retried ``max_retries`` times with exponential back-off; other HTTP errors (401, 404, ...) raise
:class:`OpenAIError` at once, and so does every failure after the last retry (callers such as
:class:`llm_agent.policy.LLMPolicy` then fall back).

The key goes to the configured endpoint only: redirects are never followed (a 3xx is an error), environment
proxies are not used, and the key is scrubbed (:class:`~llm_agent.scrub.Scrubber`) from every error message and
every reply (an endpoint that echoes the ``Authorization`` header gets ``***`` back into the run's outputs).
``timeout_s`` is a deadline for the whole request (connect, send, headers and body), not per read: a server that
trickles bytes is cut off.
Bodies over :data:`MAX_BODY_BYTES` are refused.
"""
from __future__ import annotations

import http.client
import json
import os
import socket
import threading
import time
import urllib.parse

from .backends import BackendError, ChatBackend, Completion
from .scrub import DEFAULT_KEY_ENV, Scrubber, api_key_from_env

DEFAULT_BASE_URL = "https://api.openai.com/v1"
_RETRY_STATUS = {408, 409, 429, 500, 502, 503, 504}
_LOOPBACK = {"127.0.0.1", "localhost", "::1"}
MAX_BODY_BYTES = 16 * 2 ** 20


class OpenAIError(BackendError):
    """The endpoint failed (after retries) or answered something that is not a chat completion."""


class _Transient(Exception):
    """A failure worth retrying (its message is the reason)."""


class OpenAIBackend(ChatBackend):
    """Chat completions over HTTP.

    Args:
        model: model name (e.g. ``"gpt-4o"``); default ``$OPENAI_MODEL`` or ``"gpt-4o"``.
        base_url: endpoint root including ``/v1``; default ``$OPENAI_BASE_URL`` or :data:`DEFAULT_BASE_URL`.
        api_key: default: the environment variable ``api_key_env``; required unless the endpoint is on the
            loopback interface. (Python callers only: the app's config has no ``api_key``.)
        vision: send the picture (True) or the text scene (False).
        temperature: sampling temperature (0: near-greedy).
        max_tokens: completion token limit.
        timeout_s: deadline of one request (s), from connecting to the last byte of the answer.
        max_retries: retries of transient failures; back-off ``backoff_s · 2^k`` seconds.
        json_mode: send ``response_format={"type": "json_object"}`` (the paper's setting).
        image_detail: ``"low"`` (paper), ``"high"`` or ``"auto"``.
        api_key_env: the environment variable holding the key (default ``OPENAI_API_KEY``).
    """

    def __init__(self, model: str | None = None, base_url: str | None = None, api_key: str | None = None,
                 vision: bool = True, temperature: float = 0.0, max_tokens: int = 200, timeout_s: float = 60.0,
                 max_retries: int = 3, backoff_s: float = 1.0, json_mode: bool = True, image_detail: str = "low",
                 api_key_env: str = DEFAULT_KEY_ENV):
        self.name = model or os.environ.get("OPENAI_MODEL") or "gpt-4o"
        self.base_url = (base_url or os.environ.get("OPENAI_BASE_URL") or DEFAULT_BASE_URL).rstrip("/")
        parsed = urllib.parse.urlparse(self.base_url)
        if parsed.scheme not in ("http", "https") or not parsed.hostname:
            raise ValueError(f"OpenAI base URL must be http(s)://host[:port]/..., got {self.base_url!r} "
                             "(set backend.base_url or OPENAI_BASE_URL)")
        self.api_key = api_key or api_key_from_env(api_key_env)
        if self.api_key is None and parsed.hostname not in _LOOPBACK:
            raise ValueError(f"no API key for {self.base_url}: set {api_key_env} (or name the variable with "
                             "backend.api_key_env), or point OPENAI_BASE_URL at a local server such as "
                             "`python -m llm_agent.server`")
        self._scrub = Scrubber([self.api_key])
        if int(max_retries) < 0 or not float(timeout_s) > 0:
            raise ValueError(f"need max_retries >= 0 and timeout_s > 0, got {max_retries}, {timeout_s}")
        if image_detail not in ("low", "high", "auto"):
            raise ValueError(f"image_detail must be low, high or auto, got {image_detail!r}")
        self.vision, self.temperature, self.max_tokens = bool(vision), float(temperature), int(max_tokens)
        self.timeout_s, self.max_retries, self.backoff_s = float(timeout_s), int(max_retries), float(backoff_s)
        self.json_mode, self.image_detail = bool(json_mode), image_detail
        self.url = self.base_url + "/chat/completions"

    def _payload(self, messages: list[dict], json_mode: bool, seed: int | None) -> dict:
        msgs = []
        for m in messages:  # set the image detail on image parts
            content = m.get("content")
            if isinstance(content, list):
                content = [{**p, "image_url": {**p["image_url"], "detail": self.image_detail}}
                           if p.get("type") == "image_url" else p for p in content]
            msgs.append({**m, "content": content})
        body = {"model": self.name, "messages": msgs, "temperature": self.temperature, "max_tokens": self.max_tokens}
        if json_mode and self.json_mode:
            body["response_format"] = {"type": "json_object"}
        if seed is not None:
            body["seed"] = int(seed)
        return body

    def _post(self, data: bytes, headers: dict) -> tuple[int, dict, bytes]:
        """One POST to the endpoint under a whole-request deadline: (status, headers, body). A watchdog shuts the
        socket down at the deadline, so no read can outlive it."""
        u = urllib.parse.urlsplit(self.url)
        cls = http.client.HTTPSConnection if u.scheme == "https" else http.client.HTTPConnection
        conn = cls(u.hostname, u.port, timeout=self.timeout_s)
        expired = threading.Event()
        sock = []  # the connected socket (http.client hands it to the response and forgets it)

        def cut():
            expired.set()
            for sk in sock:
                try:
                    sk.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass

        watchdog = threading.Timer(self.timeout_s, cut)
        watchdog.daemon = True
        watchdog.start()
        try:
            conn.connect()
            sock.append(conn.sock)
            if expired.is_set():
                raise TimeoutError
            conn.request("POST", u.path + (f"?{u.query}" if u.query else ""), body=data, headers=headers)
            response = conn.getresponse()
            body = response.read(MAX_BODY_BYTES + 1)
            if expired.is_set():
                raise TimeoutError
            return response.status, dict(response.getheaders()), body
        except (OSError, http.client.HTTPException) as e:
            if expired.is_set():
                raise _Transient(f"no complete answer from {self.url} within {self.timeout_s:g} s") from None
            raise _Transient(f"cannot reach {self.url}: {type(e).__name__}: {e}") from None
        finally:
            watchdog.cancel()
            conn.close()

    def _attempt(self, data: bytes, headers: dict) -> dict:
        """One request → the parsed reply; raises :class:`_Transient` (retry) or :class:`OpenAIError` (do not)."""
        status, reply_headers, body = self._post(data, headers)
        detail = body[:300].decode(errors="replace")
        if 300 <= status < 400:
            raise OpenAIError(f"{self.url} answered HTTP {status} (redirect to {reply_headers.get('Location')!r}); "
                              "redirects are not followed, so the key only goes to the configured endpoint: set "
                              "base_url to the final address")
        if status in _RETRY_STATUS or status >= 500:
            raise _Transient(f"HTTP {status} from {self.url}: {detail}")
        if status != 200:
            raise OpenAIError(f"HTTP {status} from {self.url}: {detail}")
        if len(body) > MAX_BODY_BYTES:
            raise _Transient(f"{self.url} answered more than {MAX_BODY_BYTES} bytes")
        try:
            reply = json.loads(body.decode())
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
            raise _Transient(f"{self.url} answered non-JSON ({e}): {detail}") from None
        try:
            content = reply["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise _Transient(f"{self.url} answered without choices[0].message.content: {detail}") from None
        if content is not None and not isinstance(content, str):
            raise _Transient(f"{self.url} answered a non-text message content: {detail}")
        return reply

    def complete(self, messages: list[dict], *, json_mode: bool = True, seed: int | None = None) -> Completion:
        data = json.dumps(self._payload(messages, json_mode, seed)).encode()
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        start = time.perf_counter()
        last_error = None
        for attempt in range(self.max_retries + 1):
            if attempt:
                time.sleep(self.backoff_s * 2 ** (attempt - 1))
            try:
                reply = self._attempt(data, headers)
                break
            except _Transient as e:
                last_error = str(e)
            except OpenAIError as e:
                raise OpenAIError(self._scrub(str(e))) from None
        else:
            raise OpenAIError(self._scrub(f"{last_error} (gave up after {self.max_retries + 1} attempts)"))
        latency = time.perf_counter() - start
        usage = reply.get("usage") if isinstance(reply.get("usage"), dict) else {}
        text = self._scrub(reply["choices"][0]["message"]["content"] or "")
        return Completion(text, _count(usage.get("prompt_tokens")),
                          _count(usage.get("completion_tokens")), latency,
                          self._scrub(str(reply.get("model") or self.name)))


def _count(value) -> int:
    """A token count from ``usage`` (-1 when missing or not a non-negative integer)."""
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else -1
