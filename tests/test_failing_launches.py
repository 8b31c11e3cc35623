"""A launch that fails validation prints one line naming the key and leaves no output directory behind."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _launch(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", *args], cwd=tmp_path, env=ENV, capture_output=True, text=True,
                          timeout=300)


def test_train_refused_by_validation_prints_one_line_and_writes_nothing(tmp_path):
    res = _launch(tmp_path, "training.train", "debug=tiny", "total_steps=-100")
    assert res.returncode == 2, res.stderr[-2000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert lines == ["error: bad config: total_steps must be >= 1, got -100"], res.stderr
    assert not (tmp_path / "outputs").exists()


@pytest.mark.parametrize("override, message", [
    ("env.reward_puff=-1e308", "BotEvadeConfig.reward_puff must be a finite number"),
    ("env.reward_puff=nan", "BotEvadeConfig.reward_puff must be a finite number"),
    ("eval.episodes=-2", r"eval.episodes=-2 is outside its allowed range: an integer in \[1, 1,000,000\]"),
    ("value=variance_penalized", "SACAgent cannot take the value target VariancePenalizedTarget"),
])
def test_every_validation_failure_is_a_launch_error_before_the_directory_is_written(tmp_path, override, message):
    from hydra import compose, initialize_config_dir

    from training.train import LaunchError, run

    extra = ["agent=sac"] if override.startswith("value") else []
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["debug=tiny", override, *extra])
    with pytest.raises(LaunchError, match=message):
        run(cfg, str(tmp_path / "run"), [override, *extra])
    assert not (tmp_path / "run").exists()


def test_evaluate_without_run_dir_prints_one_clear_line(tmp_path):
    res = _launch(tmp_path, "training.evaluate")
    assert res.returncode == 1
    assert res.stderr.strip() == "error: pass run_dir=<a training run directory> (the folder holding checkpoint.pt)"
    assert not any(tmp_path.iterdir())


def test_slurm_launcher_off_a_cluster_is_one_line_and_writes_nothing(tmp_path):
    env = {**ENV, "PATH": os.path.dirname(sys.executable)}   # no sbatch on PATH
    res = subprocess.run([sys.executable, "-m", "training.train", "-m", "hydra/launcher=slurm", "debug=tiny"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode != 0
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "sbatch" in lines[0] and lines[0].startswith("error:"), res.stderr
    assert not (tmp_path / "multirun").exists() and not (tmp_path / "outputs").exists()
