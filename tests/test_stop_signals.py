"""Stopping is prompt and honest: SIGINT during pretraining ends within seconds without a half-made checkpoint,
a save stuck past the deadline is abandoned on SIGTERM (previous checkpoint intact, exit 128 + signal), and the
stop message prints the exact resume command."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

from training.checkpoint import load_checkpoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _wait_for(path, proc, timeout=120):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert path.exists(), f"{path} never appeared: {proc.communicate()[1][-2000:] if proc.poll() is not None else ''}"


def test_sigint_during_pretraining_stops_within_seconds(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "training.train", f"hydra.run.dir={run}", "debug=tiny",
                             "seed_steps=122", "pretrain_updates=10000000", "total_steps=480"], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(run / "checkpoint.pt", proc)          # step 120; pretraining starts at the next step (122)
    time.sleep(2.0)
    t0 = time.time()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert time.time() - t0 < 10, "SIGINT was not acted on within seconds"
    assert proc.returncode == 128 + signal.SIGINT, err[-2000:]
    assert "during pretraining: no new checkpoint (the last one, at step 120, is kept)" in err
    assert f"resume with: python -m training.train hydra.run.dir={run}" in err and "Traceback" not in err
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["step"] == 120


STUCK = """
import pathlib, sys, time
RUN = sys.argv[1]
import training.trainer as T
real, calls = T.save_checkpoint, []
def save(path, state):
    calls.append(pathlib.Path(path).name == "checkpoint.pt")   # best.pt saves do not count
    if sum(calls) > 1 and calls[-1]:         # the second checkpoint save never ends
        pathlib.Path(RUN, "stuck").write_text("")
        while True:
            time.sleep(1)
    return real(path, state)
T.save_checkpoint = save
T.Trainer.stop_deadline_s = 2.0
import runpy
sys.argv = ["train", "hydra.run.dir=" + RUN, "debug=tiny", "total_steps=480"]
runpy.run_module("training.train", run_name="__main__", alter_sys=True)
"""


def test_a_stuck_save_ends_on_sigterm_within_the_deadline(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", STUCK, str(run)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for(run / "stuck", proc)
    t0 = time.time()
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert time.time() - t0 < 2.0 + 5, "the stuck save kept the process alive past the deadline"
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "did not finish within 2 s and was abandoned" in err and "hydra.run.dir=" in err
    assert load_checkpoint(run / "checkpoint.pt")["counters"]["step"] == 120      # the previous one, intact


def test_a_stop_during_an_evaluation_ends_it_at_the_next_env_step(tmp_path):
    """In process: with the stop flag set, an evaluation ends at its first env step instead of running its
    episodes (the run then exits without a new checkpoint, as during pretraining)."""
    import pytest
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from training.trainer import Trainer, _Abandoned

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=["debug=tiny", "agent=dqn"]), resolve=True, enum_to_str=True)
    trainer = Trainer(cfg, tmp_path)
    trainer._stop = signal.SIGINT
    with pytest.raises(_Abandoned, match="an evaluation"):
        trainer.evaluate()
