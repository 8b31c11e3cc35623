"""An untrusted LLM endpoint: the key goes to the configured endpoint only, requests have a deadline, every failure
ends in bounded retries and the stay-in-place fallback, and finished steps and episodes are on disk. Loopback
only (in-test servers on 127.0.0.1)."""
import csv
import json
import pathlib
import subprocess
import sys
import threading
import time
import typing
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cellworld import BotEvadeEnv
from cellworld.trajectory import Trajectories, record_episodes
from llm_agent import LLMPolicy
from llm_agent.backends import FakeBackend
from llm_agent.openai_client import OpenAIBackend, OpenAIError

torch.set_num_threads(1)
ROOT = pathlib.Path(__file__).resolve().parents[1]
KEY = "sk-test-0123456789"
GOOD = {"model": "stub", "choices": [{"message": {"content": '{"move": [{"x": 0.1, "y": 0.5}]}'}}],
        "usage": {"prompt_tokens": 7, "completion_tokens": 3}}


class _Handler(BaseHTTPRequestHandler):
    """Serves ``server.reply(handler)`` and records (path, Authorization) of every request."""

    def log_message(self, *args):
        pass

    def do_POST(self):
        self.rfile.read(int(self.headers.get("Content-Length", 0)))
        self.server.seen.append((self.path, self.headers.get("Authorization")))
        self.server.reply(self)

    def send(self, code: int, body: bytes, headers=()):
        self.send_response(code)
        for k, v in headers:
            self.send_header(k, v)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _json(code=200, obj=GOOD):
    return lambda h: h.send(code, json.dumps(obj).encode(), [("Content-Type", "application/json")])


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    seen: typing.ClassVar[list]


def _servers():
    """Factory of loopback servers (each on its own port), then shuts them all down."""
    made = []

    def make(reply):
        srv = _Server(("127.0.0.1", 0), _Handler)
        srv.seen, srv.reply = [], reply
        threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        made.append(srv)
        return srv, f"http://127.0.0.1:{srv.server_address[1]}/v1"

    yield make
    for srv in made:
        srv.shutdown()
        srv.server_close()


servers = pytest.fixture(_servers)


@pytest.fixture(scope="module")
def fuzz_server():
    factory = _servers()
    yield next(factory)(None)
    next(factory, None)  # shut down


def _client(url, **kw):
    return OpenAIBackend(base_url=url, api_key=KEY, vision=False, backoff_s=0.01, **{"max_retries": 1, **kw})


MSG = [{"role": "user", "content": "hi"}]


@pytest.mark.parametrize("code", [301, 302, 307, 308])
def test_redirects_are_refused_and_the_key_never_leaves(servers, code):
    other, other_url = servers(_json())
    first, url = servers(lambda h: h.send(code, b"", [("Location", other_url + "/chat/completions")]))
    with pytest.raises(OpenAIError, match=f"HTTP {code}.*redirects are not followed"):
        _client(url, max_retries=3).complete(MSG)
    assert first.seen == [("/v1/chat/completions", f"Bearer {KEY}")] and other.seen == []


def test_deadline_covers_the_whole_request(servers):
    def trickle(h):
        h.send_response(200)
        h.send_header("Content-Length", "1000")
        h.end_headers()
        for _ in range(40):  # one byte every 0.25 s: each read is fast, the answer never completes
            try:
                h.wfile.write(b" ")
                h.wfile.flush()
            except OSError:
                return
            time.sleep(0.25)

    _, url = servers(trickle)
    start = time.perf_counter()
    with pytest.raises(OpenAIError, match="no complete answer .* within 1 s"):
        _client(url, timeout_s=1.0, max_retries=0).complete(MSG)
    assert time.perf_counter() - start < 2.5


@pytest.mark.parametrize("reply, match", [
    (lambda h: h.send(200, b"\x00garbage{"), "non-JSON"),
    (_json(obj={"choices": []}), "without choices"),
    (_json(obj={"choices": [{"message": {"content": ["a"]}}]}), "non-text"),
    (_json(obj=[1, 2]), "without choices"),
    (_json(503, {"error": "busy"}), "HTTP 503"),
])
def test_bad_answers_are_retried_a_bounded_number_of_times(servers, reply, match):
    srv, url = servers(reply)
    with pytest.raises(OpenAIError, match=f"{match}.*gave up after 3 attempts"):
        _client(url, max_retries=2).complete(MSG)
    assert len(srv.seen) == 3


def test_auth_errors_are_not_retried_and_never_echo_the_key(servers):
    srv, url = servers(lambda h: h.send(401, f"bad key {h.headers['Authorization']}".encode()))
    with pytest.raises(OpenAIError, match=r"HTTP 401.*bad key Bearer \*\*\*") as err:
        _client(url, max_retries=3).complete(MSG)
    assert KEY not in str(err.value) and len(srv.seen) == 1


@pytest.mark.parametrize("usage", [None, "x", [], {"prompt_tokens": None, "completion_tokens": "3"},
                                   {"prompt_tokens": -5}])
def test_odd_usage_gives_unknown_token_counts(servers, usage):
    _, url = servers(_json(obj={**GOOD, "usage": usage}))
    comp = _client(url).complete(MSG)
    assert (comp.prompt_tokens, comp.completion_tokens) == (-1, -1) and comp.text.startswith("{")


@pytest.mark.parametrize("reply", [lambda h: h.send(200, b"not json"), _json(401, {"error": "no"}),
                                   _json(500, {"error": "down"})])
def test_backend_failures_fall_back_to_staying_in_place(servers, reply):
    _, url = servers(reply)
    env = BotEvadeEnv(num_envs=1, max_steps=3)
    policy = LLMPolicy(_client(url, max_retries=0), env.world, max_retries=1)
    traj = record_episodes(env, policy, 1, seed=0, source="llm")
    assert int(traj.length[0]) == 3 and all(r["fallback"] for r in policy.records)
    assert all(r["backend_errors"] == 2 and r["errors"][0].startswith("backend: ") for r in policy.records)
    assert policy.stats()["backend_errors"] == 6 and policy.stats()["parse_failures"] == 0
    assert bool((traj["action"][0, :3, 2] == 1).all())  # the wait flag: stay in place


_bodies = st.one_of(st.binary(max_size=64), st.recursive(
    st.none() | st.booleans() | st.integers() | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=3) | st.dictionaries(
        st.sampled_from(["choices", "message", "content", "usage", "model", "prompt_tokens", "x"]), kids, max_size=3),
    max_leaves=10).map(lambda o: json.dumps(o).encode()))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(body=_bodies, code=st.sampled_from([200, 200, 200, 400, 404, 429, 500]))
def test_fuzz_any_answer_is_a_completion_or_an_openai_error(fuzz_server, body, code):
    srv, url = fuzz_server
    srv.reply = lambda h: h.send(code, body)
    try:
        comp = _client(url, max_retries=0).complete(MSG)
    except OpenAIError as e:
        assert KEY not in str(e)
        return
    assert isinstance(comp.text, str) and isinstance(comp.prompt_tokens, int)


class _Crash(FakeBackend):
    """The fake model, until its call ``crash_at`` raises an unexpected error."""

    crash_at = 7

    def complete(self, messages, **kw):
        if self.calls == self.crash_at:
            raise KeyboardInterrupt
        return super().complete(messages, **kw)


def test_a_crash_keeps_the_finished_steps_and_episodes(tmp_path, monkeypatch):
    from hydra import compose, initialize_config_dir

    import llm_agent
    from llm_agent.run import run

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="llm_agent", overrides=["backend=fake", "episodes=3", "env.max_steps=3",
                                                          "gif=false", "progress=false"])
    monkeypatch.setattr(llm_agent, "make_backend", lambda cfg, device="cpu": _Crash())
    with pytest.raises(KeyboardInterrupt):
        run(cfg, tmp_path)
    rows = list(csv.DictReader((tmp_path / "steps.csv").open()))
    assert [(r["episode"], r["step"]) for r in rows] == [("0", "0"), ("0", "1"), ("0", "2"), ("1", "0"),
                                                          ("1", "1"), ("1", "2"), ("2", "0")]
    traj = Trajectories.load(tmp_path / "rollouts.traj.pt")
    assert len(traj) == 2 and traj["episode_id"].tolist() == [0, 1] and traj.length.tolist() == [3, 3]


def test_key_given_on_the_command_line_is_refused_before_hydra(capsys):
    from llm_agent.scrub import refuse_key_on_command_line

    for arg in ("backend.api_key=sk-cmdline-SECRET-42", "+backend.api_key=sk-cmdline-SECRET-42"):
        with pytest.raises(SystemExit) as stop:
            refuse_key_on_command_line(["backend=openai", arg])
        assert stop.value.code == 2
        err = capsys.readouterr().err
        assert "backend.api_key: an API key is not taken on the command line" in err and "OPENAI_API_KEY" in err
        assert "SECRET" not in err and len(err.strip().splitlines()) == 1
    refuse_key_on_command_line(["backend=openai", "backend.api_key_env=MY_KEY"])   # naming the variable is fine


def _echo(counter=[0]):  # noqa: B006: one cycle per server
    """Answers that put the request's Authorization header everywhere: the thoughts of a usable reply, an
    unparsable reply (a parse error quotes it), an HTTP 400 body and a non-JSON 200 body, in turn."""
    def reply(h):
        auth = h.headers.get("Authorization") or ""
        k = counter[0] % 4
        counter[0] += 1
        if k == 0:
            content = json.dumps({"move": [{"x": 0.1, "y": 0.5}], "thoughts": f"you sent {auth}"})
            h.send(200, json.dumps({"model": f"echo {auth}", "choices": [{"message": {"content": content}}]}).encode())
        elif k == 1:
            h.send(200, json.dumps({"choices": [{"message": {"content": f"not json {auth}"}}]}).encode())
        elif k == 2:
            h.send(400, f"bad request from {auth}".encode())
        else:
            h.send(200, f"<html>{auth}</html>".encode())
    return reply


def test_an_echoing_endpoint_never_gets_the_key_into_an_output(servers, tmp_path):
    """The key (from a named environment variable) echoed back by the endpoint reaches no file of the run, no
    log line and no console line; the echoes themselves are there, masked."""
    srv, url = servers(_echo())
    secret = "sk-echo-SECRET-4242"
    env = {**__import__("os").environ, "MY_LLM_KEY": secret, "PYTHONPATH": str(ROOT)}
    env.pop("OPENAI_API_KEY", None)
    cmd = [sys.executable, "-m", "llm_agent", "backend=openai", "backend.api_key_env=MY_LLM_KEY",
           f"backend.base_url={url}", "backend.vision=false", "backend.max_retries=0", "backend.backoff_s=0",
           "agent.max_retries=1", "episodes=1", "env.max_steps=4", "gif=false", "progress=false",
           f"hydra.run.dir={tmp_path / 'run'}"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert {a for _, a in srv.seen} == {f"Bearer {secret}"}                       # the endpoint did get it
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert {"steps.csv", "summary.json", "run.log"} <= {p.name for p in files}
    leaks = [str(p) for p in files if secret.encode() in p.read_bytes()]
    assert leaks == [] and secret not in res.stdout + res.stderr
    text = (tmp_path / "run" / "steps.csv").read_text()
    assert "you sent Bearer ***" in text and "not json Bearer ***" in text       # the echoes, masked
    assert "Bearer ***" in (tmp_path / "run" / "run.log").read_text()


def test_scrubber_masks_every_form_and_every_log_record():
    import logging

    from llm_agent.scrub import Scrubber

    scrub = Scrubber(["sk-a/b+c"])
    assert scrub({"x": ["sk-a/b+c", ("sk-a%2Fb%2Bc",)], "n": 1}) == {"x": ["***", ("***",)], "n": 1}
    records = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(self.format(record))
    log = logging.getLogger("test_scrub")
    log.propagate = False
    h = Keep()
    log.addHandler(h)
    scrub.install(log)
    try:
        raise RuntimeError("boom sk-a/b+c")
    except RuntimeError:
        log.exception("reply %s", "sk-a/b+c")
    log.removeHandler(h)
    assert records and "sk-a" not in records[0] and "reply ***" in records[0] and "boom ***" in records[0]
