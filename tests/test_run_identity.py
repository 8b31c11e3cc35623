"""Run identity and resume: a run directory is one run with one config; resume, signals, finished runs and the
submitit (SLURM) path behave as documented in training/train.py."""
from __future__ import annotations

import csv
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml

from training.checkpoint import load_checkpoint
from training.run_dir import RunDirError, RunLock, config_diff, open_run
from training.train import run_id

ROOT = pathlib.Path(__file__).resolve().parents[1]
TRAIN = [sys.executable, "-m", "training.train"]


def _train(run_dir, *extra, check=True):
    return subprocess.run([*TRAIN, f"hydra.run.dir={run_dir}", "progress=false", *extra], cwd=ROOT,
                          capture_output=True, text=True, check=check)


def _steps(path) -> list[int]:
    with open(path) as f:
        return [int(r["step"]) for r in csv.DictReader(f)]


def _wait_for(path, proc, timeout=120):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert path.exists(), f"{path} never appeared"


def _strict_json(path):
    def bad(constant):
        raise ValueError(f"{path} holds {constant}: not JSON")
    return json.loads(pathlib.Path(path).read_text(), parse_constant=bad)


LONG = ["debug=tiny", "total_steps=600", "checkpoint.every=120", "eval.every=200"]


@pytest.mark.parametrize("sig", [pytest.param(signal.SIGTERM, marks=pytest.mark.slow), signal.SIGINT])  # ~30 s each
def test_signal_checkpoints_and_resume_joins_the_curves(tmp_path, sig):
    """SIGTERM / Ctrl-C: a checkpoint at the step the signal arrived, exit 128+signal without a traceback; the
    resumed run's CSVs join the first part's without a gap or a duplicate and equal an uninterrupted run's."""
    straight, cut = tmp_path / "straight", tmp_path / "cut"
    _train(straight, *LONG)
    proc = subprocess.Popen([*TRAIN, f"hydra.run.dir={cut}", "progress=false", *LONG], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(cut / "checkpoint.pt", proc)
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err, err
    step = load_checkpoint(cut / "checkpoint.pt")["counters"]["step"]
    # a signal that lands inside a validation pass keeps the last periodic checkpoint instead (the pass is not
    # cut short to save a step that the resumed run would re-evaluate); either way the curves must join
    if "checkpoint saved" in err:                              # the checkpoint is at the step the signal came
        assert max(_steps(cut / "train.csv")) <= step
    else:                                                      # rows past the kept checkpoint: the resume drops them
        assert f"no new checkpoint (the last one, at step {step}, is kept)" in err, err
    assert 0 < step < 600
    out = _train(cut).stdout                                  # hydra.run.dir alone: the stored config
    assert f"resuming {cut} from step {step}" in out
    for name in ("train.csv", "eval.csv"):
        steps = _steps(cut / name)
        assert steps == sorted(set(steps)), name               # no step twice
        assert steps == _steps(straight / name), name          # no gap
    cols = lambda p: [r[:6] for r in csv.reader(open(p / "eval.csv"))]  # noqa: E731 (drop the timings)
    path = "checkpoint at the signal" if "checkpoint saved" in err else "the periodic checkpoint kept"
    segments = [_strict_json(d / "summary.json").get("hardware_segments") for d in (cut, straight)]
    assert cols(cut) == cols(straight), (f"resumed from step {step} ({path}); hardware segments (cut, straight): "
                                         f"{segments}; the first part's stderr:\n{err[-3000:]}")


def test_resume_refuses_a_different_config_and_keeps_the_record(tmp_path):
    run = tmp_path / "run"
    _train(run, "debug=tiny", "total_steps=120", "experiment=tisb")
    record = {p: (run / ".hydra" / p).read_bytes() for p in ("config.yaml", "overrides.yaml")}
    res = _train(run, "seed=1", check=False)
    assert res.returncode == 2 and "seed: 0 (stored) -> 1 (this launch)" in res.stderr
    from hydra import initialize_config_dir

    from training.train import _compose

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):   # the same check, in-process
        for overrides, message in [(["experiment=per"], "buffer.sampler._target_: 'replay.TISBSampler' (stored) -> "
                                                        "'replay.PrioritizedWindowSampler'"),
                                   (["resume=false"], "resume=false never reuses a run directory")]:
            with pytest.raises(RunDirError, match=re.escape(message)):
                open_run(run, _compose(overrides), overrides, _compose)
    assert {p: (run / ".hydra" / p).read_bytes() for p in record} == record
    # the stored overrides given again, or runtime-only keys, are fine: the run is finished and left alone
    before = (run / "summary.json").read_bytes()
    out = _train(run, "experiment=tisb", "debug=tiny", "num_threads=1").stdout
    assert "nothing to do" in out and (run / "summary.json").read_bytes() == before


def test_run_without_checkpoint_starts_clean(tmp_path):
    """A run killed before its first checkpoint restarts from scratch: the old CSV rows are removed, not
    appended to."""
    run = tmp_path / "run"
    proc = subprocess.Popen([*TRAIN, f"hydra.run.dir={run}", "progress=false", *LONG, "checkpoint.every=100000"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(run / "train.csv", proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (run / "checkpoint.pt").exists() and (run / "train.csv").exists()
    out = _train(run).stdout
    assert out.count("starting from scratch") == 1
    steps = _steps(run / "train.csv")
    assert steps == sorted(set(steps)) and steps[-1] == 600


def test_summary_is_strict_json(tmp_path):
    _train(tmp_path / "run", "debug=tiny", "total_steps=120")
    summary = _strict_json(tmp_path / "run" / "summary.json")
    assert summary["finished"] is True and summary["eval_steps_to_goal"] is None  # no goal yet: null, not NaN


def test_open_run_unit(tmp_path):
    cfg = {"seed": 0, "agent": {"lr": 1e-3}, "progress": True}
    assert open_run(tmp_path, cfg, ["seed=0"], compose=None) == cfg
    stored = yaml.safe_load((tmp_path / ".hydra" / "config.yaml").read_text())
    assert stored == cfg
    same = open_run(tmp_path, {**cfg, "progress": False}, ["progress=false"], compose=None)
    assert same["progress"] is False and same["seed"] == 0                      # runtime keys may change
    with pytest.raises(RunDirError, match="agent.lr"):
        open_run(tmp_path, cfg, ["agent.lr=0.1"], compose=lambda o: {**cfg, "agent": {"lr": 0.1}})
    assert config_diff({"a": {"b": 1}}, {"a": {"b": 1, "c": 2}}) == {"a.c": ("<absent>", 2)}


def test_run_lock_refuses_a_live_owner(tmp_path):
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:                                                        # a live owner holding the lock
        try:
            with RunLock(tmp_path):
                os.write(w, b"1")
                time.sleep(30)
        finally:
            os._exit(0)
    try:
        assert os.read(r, 1) == b"1"
        with pytest.raises(RunDirError, match=f"another process \\(pid {pid}\\)"):
            with RunLock(tmp_path):
                pass
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    (tmp_path / "run.lock").write_text("999999999")                     # a dead owner's file (or an empty one)
    with RunLock(tmp_path):
        assert (tmp_path / "run.lock").read_text() == str(os.getpid())
    assert not (tmp_path / "run.lock").exists()


def test_run_id_is_path_safe_and_unique():
    assert run_id("") == "defaults"
    assert run_id("agent.lr=1e-3,seed=0") == "agent.lr=1e-3,seed=0"
    a, b = run_id("data.paths=[a/b]"), run_id("data.paths=[a-b]")
    assert "/" not in a and a != b
    assert len(run_id("x=" + "y" * 500)) <= 120


def test_submitit_local_job_is_requeued_and_resumes(tmp_path):
    """The SLURM path through submitit's local executor: the job gets submitit's preemption signal (SIGUSR2),
    checkpoints, is requeued by submitit and resumes to the end in the same directory."""
    sweep = tmp_path / "sweep"
    proc = subprocess.Popen([*TRAIN, "-m", "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
                             *LONG, "progress=false", "seed=0", f"hydra.sweep.dir={sweep}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 180
    ckpts = []
    while not ckpts and time.time() < deadline and proc.poll() is None:
        ckpts = list(sweep.glob("*/checkpoint.pt"))
        time.sleep(0.1)
    assert ckpts, "the job never checkpointed"
    run = ckpts[0].parent
    pid = int((run / "run.lock").read_text())
    os.kill(pid, signal.SIGUSR2)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    logs = "".join(p.read_text() for p in sweep.glob(".submitit/*/*_log.*"))
    assert "Requeued job" in logs and "resuming" in logs, logs[-3000:]
    steps = _steps(run / "train.csv")
    assert steps == sorted(set(steps)) and steps[-1] == 600
    assert _strict_json(run / "summary.json")["step"] == 600


def test_run_stored_before_targets_still_resumes(tmp_path):
    """A run directory whose stored config predates the ``_target_`` keys (no key is built from it) is still
    opened with its stored values: the build keys come from its overrides recomposed."""
    run = tmp_path / "run"
    _train(run, "debug=tiny", "total_steps=120", "agent=dqn", "buffer=per")
    path = run / ".hydra" / "config.yaml"

    def strip(node):
        return {k: strip(v) for k, v in node.items() if k not in ("_target_", "_partial_")} if isinstance(node, dict) \
            else node
    path.write_text(yaml.safe_dump(strip(yaml.safe_load(path.read_text())), sort_keys=False))
    (run / "summary.json").unlink()                                      # unfinished: it must build and resume
    out = _train(run).stdout
    assert "resuming" in out and (run / "summary.json").exists()
