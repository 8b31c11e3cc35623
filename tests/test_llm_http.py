"""The OpenAI-compatible client over real HTTP: against ``python -m llm_agent.server`` (fake backend) started
as a separate process, and against in-test stub servers for retries and errors. Loopback only."""
import json
import os
import subprocess
import sys
import threading
import typing
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest
import torch

from cellworld import BotEvadeEnv
from cellworld.trajectory import record_episodes
from llm_agent import LLMPolicy
from llm_agent.openai_client import OpenAIBackend, OpenAIError
from llm_agent.server import serve

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def server_url():
    """``python -m llm_agent.server --backend fake --port 0`` in a subprocess; yields its base URL."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "llm_agent.server", "--backend", "fake", "--port", "0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = proc.stdout.readline()  # "listening on http://127.0.0.1:PORT/v1 (model fake)"
        assert line.startswith("listening on "), line
        yield line.split()[2]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_chat_completion_over_http_to_a_server_process(server_url):
    client = OpenAIBackend(model="fake", base_url=server_url, vision=False, max_retries=0)
    comp = client.complete([{"role": "system", "content": "Reply in JSON."},
                            {"role": "user", "content": "You are at (x=0.050, y=0.500)"}])
    reply = json.loads(comp.text)
    assert reply["move"][0]["x"] > 0.05 and comp.prompt_tokens > 0 and comp.completion_tokens > 0
    assert comp.model == "fake" and comp.latency_s > 0


def test_policy_drives_the_arena_through_the_http_client(server_url):
    env = BotEvadeEnv(num_envs=1, max_steps=4)
    for vision in (False, True):  # the picture travels as a base64 data URL in the request
        client = OpenAIBackend(model="fake", base_url=server_url, vision=vision)
        policy = LLMPolicy(client, env.world, image_size=128)
        traj = record_episodes(env, policy, 1, seed=0, source="llm")
        assert int(traj.length[0]) == 4 and not any(r["fallback"] for r in policy.records)
        assert traj["prey_pose"][0, -1, 0] > traj["prey_pose"][0, 0, 0]  # it moved towards the goal


def test_server_answers_models_and_rejects_bad_requests(server_url):
    import urllib.error
    import urllib.request

    with urllib.request.urlopen(server_url + "/models", timeout=10) as r:
        assert json.loads(r.read())["data"][0]["id"] == "fake"
    req = urllib.request.Request(server_url + "/chat/completions", data=b'{"no": "messages"}', method="POST",
                                 headers={"Content-Type": "application/json"})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=10)
    assert e.value.code == 400


class _Stub(BaseHTTPRequestHandler):
    """Answers 429 for the first ``fail`` requests, then a fixed completion; records the request bodies."""

    fail = 0
    status = 429
    bodies: typing.ClassVar[list] = []

    def log_message(self, *args):
        pass

    def do_POST(self):
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        type(self).bodies.append({"body": body, "auth": self.headers.get("Authorization")})
        if type(self).fail > 0:
            type(self).fail -= 1
            data, code = b'{"error": {"message": "slow down"}}', type(self).status
        else:
            data, code = json.dumps({"model": "stub", "choices": [{"message": {"content": '{"x": 1}'}}],
                                     "usage": {"prompt_tokens": 7, "completion_tokens": 3}}).encode(), 200
        self.send_response(code)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)


@pytest.fixture
def stub():
    _Stub.fail, _Stub.status, _Stub.bodies = 0, 429, []
    srv = HTTPServer(("127.0.0.1", 0), _Stub)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}/v1"
    srv.shutdown()
    srv.server_close()


def test_request_body_follows_the_paper(stub):
    client = OpenAIBackend(model="gpt-4o", base_url=stub, api_key="sk-test", max_retries=0, image_detail="low")
    msgs = [{"role": "user", "content": [{"type": "image_url", "image_url": {"url": "data:image/png;base64,AA"}}]}]
    comp = client.complete(msgs, seed=5)
    sent = _Stub.bodies[0]
    assert sent["auth"] == "Bearer sk-test"
    assert sent["body"]["response_format"] == {"type": "json_object"} and sent["body"]["model"] == "gpt-4o"
    assert sent["body"]["messages"][0]["content"][0]["image_url"]["detail"] == "low" and sent["body"]["seed"] == 5
    assert (comp.text, comp.prompt_tokens, comp.completion_tokens, comp.model) == ('{"x": 1}', 7, 3, "stub")


def test_transient_errors_are_retried_a_bounded_number_of_times(stub):
    _Stub.fail = 2
    client = OpenAIBackend(base_url=stub, max_retries=2, backoff_s=0.01)
    assert client.complete([{"role": "user", "content": "hi"}]).text == '{"x": 1}'
    assert len(_Stub.bodies) == 3
    _Stub.fail, _Stub.bodies[:] = 5, []
    with pytest.raises(OpenAIError, match="gave up after 2 attempts"):
        OpenAIBackend(base_url=stub, max_retries=1, backoff_s=0.01).complete([{"role": "user", "content": "hi"}])
    assert len(_Stub.bodies) == 2


def test_client_errors_are_not_retried(stub):
    _Stub.fail, _Stub.status = 5, 401
    with pytest.raises(OpenAIError, match="HTTP 401"):
        OpenAIBackend(base_url=stub, max_retries=3, backoff_s=0.01).complete([{"role": "user", "content": "hi"}])
    assert len(_Stub.bodies) == 1


def test_unreachable_endpoint_gives_a_clear_error():
    srv = HTTPServer(("127.0.0.1", 0), _Stub)  # bind to get a free port, then close it
    port = srv.server_address[1]
    srv.server_close()
    client = OpenAIBackend(base_url=f"http://127.0.0.1:{port}/v1", max_retries=1, backoff_s=0.01, timeout_s=5)
    with pytest.raises(OpenAIError, match="cannot reach"):
        client.complete([{"role": "user", "content": "hi"}])


def test_missing_key_or_bad_url_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(ValueError, match="OPENAI_API_KEY"):
        OpenAIBackend()  # api.openai.com without a key
    with pytest.raises(ValueError, match="base URL"):
        OpenAIBackend(base_url="127.0.0.1:8000")
    monkeypatch.setenv("OPENAI_BASE_URL", "http://localhost:9/v1")
    assert OpenAIBackend().base_url == "http://localhost:9/v1"  # loopback: no key needed
    monkeypatch.setenv("OPENAI_API_KEY", "sk-env")
    monkeypatch.setenv("OPENAI_BASE_URL", "https://example.invalid/v1")
    assert OpenAIBackend().api_key == "sk-env"  # constructing contacts nothing


def test_server_refuses_non_loopback_hosts():
    from llm_agent.backends import FakeBackend

    with pytest.raises(ValueError, match="loopback"):
        serve(FakeBackend(), host="0.0.0.0", port=0)
