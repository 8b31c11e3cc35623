"""Every output directory is an identity: two launches of an app in the same second write to two directories."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import training.run_dir  # noqa: F401  (the launch_id resolver)

ROOT = pathlib.Path(__file__).resolve().parents[1]
APPS = {"train": [], "evaluate": ["run_dir=some/run"], "policy_kl": ["reference=some/run"], "analyze": [],
        "llm_agent": ["backend=fake"]}


def _run_dir_in_child(cfg) -> str:
    """hydra.run.dir as a freshly forked process (a launch of its own) resolves it."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.write(w, str(OmegaConf.select(cfg, "hydra.run.dir")).encode())
        finally:
            os._exit(0)
    os.close(w)
    out = b""
    while chunk := os.read(r, 4096):
        out += chunk
    os.close(r)
    os.waitpid(pid, 0)
    return out.decode()


@pytest.mark.parametrize("app", sorted(APPS))
def test_two_launches_in_one_second_get_two_directories(app):
    import llm_agent.run  # noqa: F401  (registers the backend schemas)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name=app, overrides=APPS[app], return_hydra_config=True)
    a, b = _run_dir_in_child(cfg), _run_dir_in_child(cfg)
    assert a and b and a != b
    assert str(os.getpid()) not in a


def test_two_llm_runs_started_together_keep_both_results(tmp_path):
    cmd = [sys.executable, "-m", "llm_agent", "backend=fake", "episodes=1", "env.max_steps=2", "gif=false",
           "progress=false"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    runs = sorted((tmp_path / "outputs" / "llm_agent" / "fake").iterdir())
    assert len(runs) == 2 and all((r / "steps.csv").is_file() and (r / "summary.json").is_file() for r in runs)
