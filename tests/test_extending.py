"""The extension route of docs/EXTENDING.md, exactly as written there: its plugin files are written from the page
into a fresh folder, and its commands run unmodified in a subprocess (no project file edited, no schema registered
by the test)."""
from __future__ import annotations

import json
import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "EXTENDING.md").read_text()


def _files() -> dict[str, str]:
    """``myplugins/...`` path → the code block that follows its name on the page."""
    found = re.findall(r"`(myplugins/[^`]+)`[^\n]*\n(?:[^\n]*\n)*?\n```(?:python|yaml)\n(.*?)```", DOC, re.S)
    return dict(found)


def _commands() -> list[str]:
    return re.search(r"```bash\n(.*?)```", DOC, re.S).group(1).strip().splitlines()


def test_the_page_holds_the_plugin_and_its_commands():
    assert set(_files()) == {"myplugins/mypkg.py", "myplugins/conf/buffer/sampler/thinned.yaml",
                             "myplugins/conf/value/clipped_td.yaml", "myplugins/conf/agent/loss/decayed.yaml",
                             "myplugins/conf/agent/planner/damped.yaml"}
    assert len(_commands()) == 4 and all(c.startswith("python -m training.train plugins=") for c in _commands())


@pytest.fixture(scope="module")
def plugin_runs(tmp_path_factory):
    """The documented commands, run from a folder holding only the plugin (micebench on the path, as installed)."""
    work = tmp_path_factory.mktemp("work")
    for name, body in _files().items():
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        (work / name).write_text(body)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    results = []
    for cmd in _commands():
        argv = shlex.split(cmd)
        assert argv[:3] == ["python", "-m", "training.train"]
        results.append(subprocess.run([sys.executable, *argv[1:]], cwd=work, env=env, capture_output=True,
                                      text=True, timeout=600))
    return work, results


def test_the_documented_commands_train_with_the_plugin(plugin_runs):
    work, results = plugin_runs
    for res in results:
        assert res.returncode == 0, res.stderr[-2000:]
    for run in ("runs/thinned", "runs/clipped", "runs/decayed", "runs/damped"):
        summary = json.loads((work / run / "summary.json").read_text())
        assert summary["finished"] and summary["updates"] > 0
    import yaml

    thinned = yaml.safe_load((work / "runs/thinned/.hydra/config.yaml").read_text())
    sampler = thinned["buffer"]["sampler"]
    assert sampler["_target_"] == "myplugins.mypkg.ThinnedSampler" and sampler["stride"] == 3
    assert thinned["plugins"] == ["myplugins.mypkg"]
    clipped = yaml.safe_load((work / "runs/clipped/.hydra/config.yaml").read_text())
    assert clipped["value"]["_target_"] == "myplugins.mypkg.ClippedTDTarget" and clipped["value"]["high"] == 0.5
    loss = yaml.safe_load((work / "runs/decayed/.hydra/config.yaml").read_text())["agent"]["loss"]
    assert loss["_target_"] == "myplugins.mypkg.DecayedHorizonLoss" and loss["decay"] == 0.0 and loss["rho"] == 0.7
    planner = yaml.safe_load((work / "runs/damped/.hydra/config.yaml").read_text())["agent"]["planner"]
    assert planner["_target_"] == "myplugins.mypkg.DampedPlanner" and planner["damping"] == 0.25
    assert planner["iterations"] == 2          # debug=tiny's planner reaches the plugin's (its base class's options)


@pytest.mark.parametrize("index,good,bad", [(0, "buffer.sampler.stride=3", "buffer.sampler.stride=abc"),
                                            (2, "agent.loss.rho=0.7", "agent.loss.decay=abc"),
                                            (3, "agent.planner.damping=0.25", "agent.planner.dampin=0.25")])
def test_the_plugin_schema_checks_its_options_at_compose_time(plugin_runs, index, good, bad):
    work, _ = plugin_runs
    cmd = shlex.split(_commands()[index].replace(good, bad))
    res = subprocess.run([sys.executable, *cmd[1:]], cwd=work, env={**os.environ, "PYTHONPATH": str(ROOT)},
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and bad.split("=")[0].split(".")[-1] in res.stderr
