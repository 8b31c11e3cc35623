"""What the main job tells a researcher: a resumed run names its stored experiment and seed (not the command
line's defaults), the last line says which directory was written and what it holds (the run's learning curve
among it), and the console is the only log (no ``train.log``)."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def test_a_resumed_run_names_its_stored_experiment_and_seed_and_lists_its_directory(tmp_path):
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "training.train", f"hydra.run.dir={run}", "debug=tiny",
                             "experiment=tisb", "seed=1", "total_steps=360"], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (run / "checkpoint.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGINT, err[-2000:]
    res = subprocess.run([sys.executable, "-m", "training.train", f"hydra.run.dir={run}"], cwd=ROOT, env=ENV,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stdout.strip().splitlines()
    assert any(line.startswith(f"resuming {run} from step ") and line.endswith("(tisb seed 1, its stored config)")
               for line in lines), res.stdout
    assert lines[-2].startswith("tisb seed 1: 360 env steps, ")
    assert lines[-1].startswith(f"wrote {run}: ") and "checkpoint.pt (" in lines[-1] and "eval.csv (" in lines[-1]
    assert ".hydra" not in lines[-1]
    assert "learning_curve.png (" in lines[-1]              # drawn by the run itself
    assert not list(run.rglob("*.log"))                       # what the console showed is all there is
