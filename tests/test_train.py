"""Training entry point: every experiment composes and runs with debug=tiny, bad configs fail at start-up,
a killed run resumes exactly, multirun sweeps write one directory per run, evaluate writes rollouts."""
import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from cellworld.trajectory import Trajectories
from training.checkpoint import load_checkpoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")
EXPERIMENTS = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes(name):
    cfg = _compose(f"experiment={name}")
    assert cfg.experiment_name == name
    resolved = OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)
    from training.setup import check_run

    check_run(resolved)


def test_experiments_select_the_paper_components():
    assert _compose("experiment=vp_tdmpc2").buffer.sampler._target_ == "replay.TISBSampler"
    assert _compose("experiment=vp_tdmpc2").value._target_ == "losses.VariancePenalizedTarget"
    assert _compose("experiment=per").buffer.sampler._target_ == "replay.PrioritizedWindowSampler"
    assert _compose("experiment=smirl").intrinsic._target_ == "training.intrinsic.SMiRL"
    release = _compose("experiment=vp_release")
    assert release.buffer.sampler.fraction == 0.35 and release.buffer.sampler.weighting == "episode"
    assert release.buffer.sampler.fraction == 0.35 and release.batch_size == 512 and release.model.latent_dim == 512


@pytest.mark.parametrize("name", ["tdmpc2", "per", "tisb", "smirl", "smirl_tisb", "smirl_latent", "vp_tdmpc2"])
def test_every_experiment_trains_with_debug_tiny(name, tmp_path):
    from training.train import run

    overrides = [f"experiment={name}", "debug=tiny"]
    if name == "vp_tdmpc2":
        overrides.append("value.grid_size=4")
    cfg = _compose(*overrides)
    summary = run(cfg, tmp_path)
    assert summary["step"] == 240 and summary["updates"] > 5
    for f in ("train.csv", "eval.csv", "checkpoint.pt", "rollouts.traj.pt", "summary.json"):
        assert (tmp_path / f).exists(), f
    traj = Trajectories.load(tmp_path / "rollouts.traj.pt")
    assert traj.num_episodes == 2 and traj.meta["condition"] == name
    header = (tmp_path / "train.csv").read_text().splitlines()[0]
    assert "loss_value" in header and ("negative_share" in header) == (cfg.buffer.sampler._target_ == "replay.TISBSampler")


@pytest.mark.parametrize("override, message", [
    ("buffer=tisb,buffer.sampler.fraction=1.5", "fraction"),
    ("model.latent_dim=30", "divisible"),
    ("agent.planner.num_pi_trajs=600", "num_pi_trajs"),
    ("env.action=discrete", "continuous"),
    ("+env.not_an_option=1", "not_an_option"),     # "+" adds a key past the schema: the env refuses it
    ("agent=bc,buffer=per", "keeps priorities"),
    ("agent=sac,value=variance_penalized", "SACLoss takes the min"),
])
def test_bad_config_fails_at_start_up(override, message, tmp_path):
    from training.train import run

    with pytest.raises((ValueError, TypeError), match=message):
        run(_compose("debug=tiny", *override.split(",")), tmp_path)
    assert not (tmp_path / "checkpoint.pt").exists()


@pytest.mark.parametrize("override, message", [
    ("env.not_an_option=1", "not_an_option"),
    ("buffer=tisb,buffer.sampler.fractoin=0.5", "fractoin"),
    ("buffer=tisb,buffer.sampler.fraction=abc", "fraction"),
    ("buffer=tisb,buffer.sampler.mode=poool", "mode"),
    ("value=variance_penalized,value.alhpa=0.1", "alhpa"),
    ("agent=dqn,agent.lr=fast", "lr"),
    ("agent.planner.num_sample=8", "num_sample"),
    ("model.latent_dim=1.5", "latent_dim"),
    ("intrinsic=smirl,intrinsic.coef=abc", "coef"),
    ("logger=wandb,logger.wandb.projct=x", "projct"),
    ("agent=iql,data.pathz=[x]", "pathz"),             # data from the offline agent file
    ("agent=iql,data=mice,data.pathz=[x]", "pathz"),
    ("agent=iql,data=mice,data.paths=3", "paths"),
])
def test_wrong_key_or_type_fails_at_compose_time(override, message):
    """Every component's schema types its options: a misspelt key or a mistyped value is a Hydra error."""
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=message):
        _compose("debug=tiny", *override.split(","))


def test_discrete_agent_refuses_the_world_model_vp_target(tmp_path):
    from training.train import run

    with pytest.raises(ValueError, match="value=variance_penalized_q"):
        run(_compose("debug=tiny", "agent=dqn", "value=variance_penalized", "value.grid_size=3"), tmp_path)


def test_tisb_amplification_for_the_td_target_only(tmp_path):
    from training.train import run

    cfg = _compose("debug=tiny", "total_steps=120", "buffer=tisb", "buffer.transform.out_key=[next,reward_amplified]",
                   "agent.loss.target_reward_key=[next,reward_amplified]")
    assert run(cfg, tmp_path)["updates"] > 0
    from training.trainer import Trainer

    t = Trainer(OmegaConf.to_container(cfg, resolve=True, enum_to_str=True), tmp_path / "t")
    assert t.agent.loss.tensor_keys.target_reward == ("next", "reward_amplified")
    assert t.agent.loss.tensor_keys.reward == ("next", "reward")


def test_unknown_group_option_is_a_clear_hydra_error():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match="buffer"):
        _compose("buffer=nope")


def _cmd(run_dir, *extra):
    return [sys.executable, "-m", "training.train", "debug=tiny", "total_steps=600", "checkpoint.every=120",
            "eval.every=300", f"hydra.run.dir={run_dir}", *extra]


@pytest.mark.slow  # ~50 s (subprocesses); the default run resumes in-process: test_agents, test_run_identity
def test_killed_run_resumes_exactly(tmp_path):
    """Kill a run after its first checkpoint, restart it in the same directory: the result equals a run that was
    never interrupted (model weights, replay contents, CSV rows)."""
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    subprocess.run(_cmd(straight), cwd=ROOT, check=True, capture_output=True)
    proc = subprocess.Popen(_cmd(resumed), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = resumed / "checkpoint.pt"
    deadline = time.time() + 120
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    step_at_kill = load_checkpoint(ckpt)["counters"]["step"]
    assert step_at_kill < 600
    subprocess.run(_cmd(resumed), cwd=ROOT, check=True, capture_output=True)
    a = load_checkpoint(straight / "checkpoint.pt")
    b = load_checkpoint(resumed / "checkpoint.pt")
    assert a["counters"]["step"] == b["counters"]["step"] == 600
    assert a["counters"]["updates"] == b["counters"]["updates"]
    for k, v in a["agent"]["world_model"].items():
        torch.testing.assert_close(b["agent"]["world_model"][k], v, msg=k)
    assert (straight / "eval.csv").read_text().splitlines()[1:] != []
    strip = lambda p: [r.split(",")[:-3] for r in (p / "eval.csv").read_text().splitlines()]  # noqa: E731 (times)
    assert strip(straight) == strip(resumed)


@pytest.mark.slow  # ~40 s (a sweep of subprocesses); run_id naming is checked fast in test_run_identity
def test_multirun_writes_one_directory_per_run(tmp_path):
    """Every job of a sweep is its own run, whatever it sweeps over (here experiment and agent.lr), and a second
    launch of the same sweep leaves the finished runs untouched."""
    cmd = [sys.executable, "-m", "training.train", "-m", "debug=tiny", "total_steps=120", "experiment=tdmpc2,tisb",
           "agent.lr=1e-3,3e-4", "progress=false", f"hydra.sweep.dir={tmp_path}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    runs = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    assert sorted(p.name for p in runs) == sorted(f"agent.lr={lr},debug=tiny,experiment={e},total_steps=120"
                                                  for e in ("tdmpc2", "tisb") for lr in ("0.001", "0.0003"))
    for p in runs:
        cfg = yaml.safe_load((p / ".hydra" / "config.yaml").read_text())
        assert str(cfg["agent"]["lr"]) in p.name and cfg["experiment_name"] in p.name
        assert len((p / "eval.csv").read_text().splitlines()) == 2       # header + the step-120 evaluation
    before = {p: (p / "summary.json").read_bytes() for p in runs}
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    assert out.count("nothing to do") == 4
    assert {p: (p / "summary.json").read_bytes() for p in runs} == before


@pytest.mark.slow  # ~40 s (joblib workers)
def test_joblib_launcher_sweep(tmp_path):
    cmd = [sys.executable, "-m", "training.train", "-m", "hydra/launcher=local", "debug=tiny", "total_steps=120",
           "seed=0,1", f"hydra.sweep.dir={tmp_path}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    assert len(list(tmp_path.rglob("summary.json"))) == 2


def test_evaluate_writes_rollouts_and_metrics(tmp_path):
    from training.train import run

    run(_compose("debug=tiny", "total_steps=120"), tmp_path / "run")
    out = tmp_path / "eval"
    cmd = [sys.executable, "-m", "training.evaluate", f"run_dir={tmp_path / 'run'}", "episodes=3", "num_envs=2",
           "mpc=false", f"hydra.run.dir={out}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 3 and 0 <= metrics["success"] <= 1
    assert Trajectories.load(out / "rollouts.traj.pt").num_episodes == 3
    assert (out / "episode.gif").exists()
