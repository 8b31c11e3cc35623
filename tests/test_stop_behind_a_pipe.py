"""Ctrl-C behind ``| tee``: the main job's stdout and stderr go into a pipe whose reader (``tee``) is in the same
process group, SIGINT goes to the whole group (as a terminal's Ctrl-C does), ``tee`` dies and every later write
of the job fails. At every moment (training, a validation pass, a checkpoint being saved) the job still exits 130
with a checkpoint to resume from, and the resumed run finishes and says what it trained and wrote."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from training.checkpoint import load_checkpoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
JOB = ["debug=tiny", "progress=true", "total_steps=360",      # the progress bar writes to the pipe all along
       "experiment=tisb", "seed=1"]                            # not the defaults: the resume must name them

# the main job, with a marker file written at the moment to interrupt (and that moment held for a second)
HOOKED = """
import pathlib, runpy, sys, time
run, moment = sys.argv[1], sys.argv[2]
import training.trainer as T
def mark():
    pathlib.Path(run, moment).write_text("")
    time.sleep(1.0)
if moment == "checkpointing":
    real_save = T.save_checkpoint
    def save(path, state):
        if pathlib.Path(path).name == "checkpoint.pt" and not pathlib.Path(run, moment).exists():
            mark()                                    # SIGINT arrives in the middle of the first save
        return real_save(path, state)
    T.save_checkpoint = save
if moment == "evaluation":
    real_rollouts = T.Trainer.rollouts
    def rollouts(self, *a, **k):
        if self.counters["step"] == 240:              # the second validation pass, after the first checkpoint
            mark()
        return real_rollouts(self, *a, **k)
    T.Trainer.rollouts = rollouts
sys.argv = ["train", *sys.argv[3:]]
runpy.run_module("training.train", run_name="__main__", alter_sys=True)
"""


def _behind_tee(cmd, log):
    """``cmd 2>&1 | tee log`` with both in one new process group (the shell's job) → (job, tee)."""
    job = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           process_group=0)
    tee = subprocess.Popen(["tee", str(log)], stdin=job.stdout, stdout=subprocess.DEVNULL, process_group=job.pid)
    job.stdout.close()                                # only tee reads the pipe
    return job, tee


def _wait_for(path, proc, timeout=120):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert path.exists(), f"{path} never appeared (exit {proc.poll()})"


def _interrupt(tmp_path, moment: str, sig=signal.SIGINT) -> tuple[pathlib.Path, int]:
    run, log = tmp_path / "run", tmp_path / "log"
    if moment == "training":
        cmd, marker = [sys.executable, "-m", "training.train", f"hydra.run.dir={run}", *JOB], run / "checkpoint.pt"
    else:
        cmd, marker = [sys.executable, "-c", HOOKED, str(run), moment, f"hydra.run.dir={run}", *JOB], run / moment
    job, tee = _behind_tee(cmd, log)
    try:
        _wait_for(marker, job)
        time.sleep(0.3)
        os.killpg(job.pid, sig)                       # Ctrl-C: the job and tee
        code = job.wait(timeout=60)
        tee.wait(timeout=10)
    finally:
        for p in (job, tee):
            if p.poll() is None:
                p.kill()
    assert tee.returncode == -sig                      # the reader died: every later write hit a closed pipe
    assert "run directory:" in log.read_text()
    assert code == 128 + sig, log.read_text()[-3000:]
    return run, load_checkpoint(run / "checkpoint.pt")["counters"]["step"]


def _resume(run):
    """The stopped run resumed with ``hydra.run.dir`` alone: its lines name the stored experiment and seed (not the
    command line's defaults), the last one lists the directory (the run's learning curve among it), and the console
    was the only log (no ``train.log``)."""
    res = subprocess.run([sys.executable, "-m", "training.train", f"hydra.run.dir={run}"], cwd=ROOT, env=ENV,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    lines = res.stdout.strip().splitlines()
    assert any(line.startswith(f"resuming {run} from step ") and line.endswith("(tisb seed 1, its stored config)")
               for line in lines), res.stdout
    assert lines[-2].startswith("tisb seed 1: 360 env steps, ")
    assert lines[-1].startswith(f"wrote {run}: ") and "checkpoint.pt (" in lines[-1] and "eval.csv (" in lines[-1]
    assert "learning_curve.png (" in lines[-1] and ".hydra" not in lines[-1]
    assert not list(run.rglob("*.log"))
    return res


def test_ctrl_c_behind_tee_while_training_saves_and_resumes(tmp_path):
    run, step = _interrupt(tmp_path, "training")
    assert step >= 120                                 # the first periodic checkpoint or the one of the stop
    assert (run / "learning_curve.png").stat().st_size > 1000   # drawn on the stop, after the checkpoint
    _resume(run)


@pytest.mark.slow
@pytest.mark.parametrize("moment, sig", [("evaluation", signal.SIGINT), ("checkpointing", signal.SIGINT),
                                         ("training", signal.SIGHUP), ("training", signal.SIGTERM)])
def test_a_stop_behind_tee_at_other_moments(tmp_path, moment, sig):
    run, step = _interrupt(tmp_path, moment, sig)
    assert step == 120 if moment != "training" else step >= 120   # evaluation: the previous one kept
    _resume(run)


def test_a_closed_stream_is_diverted_not_raised():
    """In process: the first failed write sends the stream (and its file descriptor) to /dev/null."""
    from training.console import TolerantStream

    r, w = os.pipe()
    stream = TolerantStream(os.fdopen(w, "w", buffering=1))
    os.close(r)                                        # the reader is gone
    assert stream.write("lost\n") == 5 and stream.broken
    stream.write("also lost\n")
    stream.flush()
    stream.close()
