"""Every entry point ends by printing the directory it wrote and what is in it (:func:`cellworld.listing.
describe_dir`), so a researcher never has to guess where the results went."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

from cellworld.listing import describe_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def test_describe_dir_lists_top_level_entries_without_hidden_ones(tmp_path):
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("x")
    (tmp_path / "figures").mkdir()
    for name in ("a.png", "b.svg"):
        (tmp_path / "figures" / name).write_text("x")
    (tmp_path / "metrics.json").write_bytes(b"x" * 1500)
    (tmp_path / "eval.csv").write_text("abc")
    assert describe_dir(tmp_path) == f"wrote {tmp_path}: eval.csv (3 B), figures/ (2 files), metrics.json (1.5 kB)"
    assert describe_dir(tmp_path / "gone") == f"wrote nothing: {tmp_path / 'gone'} does not exist"


def _last_line(cmd, out):
    res = subprocess.run([sys.executable, "-m", *cmd, f"hydra.run.dir={out}"], cwd=ROOT, env=ENV,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A few seconds of offline IQL: a run directory to evaluate."""
    from hydra import compose, initialize_config_dir

    from training.train import run

    path = tmp_path_factory.mktemp("iql")
    overrides = ["agent=iql", "debug=tiny", "total_steps=60"]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        run(compose(config_name="train", overrides=overrides), str(path), overrides)
    return path


@pytest.mark.parametrize("app, args, shows", [
    ("training.evaluate", ["episodes=2", "num_envs=2", "gif=false", "progress=false"], "metrics.json ("),
    ("cellworld.demo", ["episodes=1", "num_envs=1", "env.max_steps=10", "gif=false"], "summary.json ("),
    ("llm_agent", ["backend=fake", "episodes=1", "env.max_steps=2", "gif=false", "progress=false"], "steps.csv ("),
    ("analysis.analyze", ["default_rollouts.policies=[straight]", "default_rollouts.seeds=[0]",
                          "default_rollouts.episodes_per_seed=1", "default_rollouts.num_envs=1", "progress=false"],
     "report.html ("),
])
def test_an_entry_point_ends_with_its_directory(app, args, shows, trained, tmp_path):
    if app == "training.evaluate":
        args = [f"run_dir={trained}", *args]
    line = _last_line([app, *args], tmp_path / "out")
    assert line.startswith(f"wrote {tmp_path / 'out'}: ") and shows in line, line
