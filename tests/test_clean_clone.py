"""A clone stays clean: every directory the README's commands write is ignored by git, and running them on a copy
of the checkout (``slow``: the main job, the resume example behind ``| tee``, evaluate, analyze, the demo, the
README's media script, a re-made study) leaves ``git status`` empty."""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]
APPS = {"train": [], "evaluate": ["run_dir=runs/tisb1"], "policy_kl": ["reference=runs/tisb1"], "analyze": [],
        "demo": [], "llm_agent": ["backend=fake"]}

pytestmark = pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(),
                                reason="needs a git checkout")


def _ignored(repo: pathlib.Path, path: str) -> bool:
    return subprocess.run(["git", "check-ignore", "-q", "--no-index", path], cwd=repo).returncode == 0


@pytest.mark.parametrize("app", sorted(APPS))
def test_every_app_writes_where_git_does_not_look(app):
    import cellworld.demo  # noqa: F401  (registers the policy schemas)
    import llm_agent.run  # noqa: F401  (registers the backend schemas)
    import training.run_dir  # noqa: F401  (the launch_id resolver)

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name=app, overrides=APPS[app], return_hydra_config=True)
    for key in ("run", "sweep"):
        if key == "sweep" and app in ("evaluate", "policy_kl"):
            continue                                      # no multirun use
        d = str(cfg.hydra[key].dir)
        assert _ignored(ROOT, f"{d}/x.csv"), f"{app}: hydra.{key}.dir {d} is not ignored by git"


@pytest.mark.parametrize("path", ["runs/tisb1/checkpoint.pt", "tisb1.log", "outputs/remake/ablation/summary.json",
                                  "outputs/scripts/resume.png", "build/lib/x.py", "micebench.egg-info/PKG-INFO"])
def test_the_readme_examples_outputs_are_ignored(path):
    assert _ignored(ROOT, path)


def _copy_of_checkout(dest: pathlib.Path) -> pathlib.Path:
    """The working tree's tracked and unignored files, committed in a new repository (as a fresh clone)."""
    files = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, check=True).stdout.decode().split("\0")
    for f in filter(None, files):
        if (ROOT / f).is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dest / f)
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "clone"]):
        subprocess.run(git + cmd, cwd=dest, check=True, capture_output=True)
    return dest


@pytest.mark.slow
def test_the_readme_commands_leave_a_clone_clean(tmp_path):
    clone = _copy_of_checkout(tmp_path / "clone")
    env = {**os.environ, "PYTHONPATH": str(clone)}
    py = sys.executable
    commands = [
        f"{py} -m training.train debug=tiny",
        f"{py} -m training.train experiment=tisb seed=1 hydra.run.dir=runs/tisb1 debug=tiny 2>&1 | tee tisb1.log",
        f"{py} -m training.train hydra.run.dir=runs/tisb1",
        f"{py} -m training.evaluate run_dir=runs/tisb1 episodes=2 num_envs=2",
        f"{py} -m analysis.analyze 'inputs=[runs]' progress=false",
        f"{py} -m cellworld.demo policy=cautious episodes=4 num_envs=4",
        f"{py} scripts/make_readme_media.py",
        f"{py} -m study.reproduce ablation --remake",
    ]
    for cmd in commands:
        done = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=clone, env=env, capture_output=True,
                              text=True, timeout=900)
        assert done.returncode == 0, f"{cmd}\n{done.stdout[-1500:]}\n{done.stderr[-1500:]}"
    status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=clone,
                            capture_output=True, text=True, check=True).stdout
    assert status == "", status
    assert (clone / "outputs" / "remake" / "ablation" / "summary.json").is_file()
