"""The evaluation schedule (training.trainer): small validation passes while training select the best checkpoint;
the reported evaluation of the last agent and of the best checkpoint runs once, at the end, on held-out episodes."""
import json
import pathlib

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from cellworld.trajectory import Trajectories
from training.logger import RunLogger
from training.setup import check_run
from training.trainer import Trainer

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _cfg(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["debug=tiny", *overrides])
    return OmegaConf.to_container(cfg, resolve=True, enum_to_str=True)


def test_validation_passes_are_small_and_the_reported_evaluation_is_full(tmp_path):
    cfg = _cfg("eval.validation_episodes=1", "eval.episodes=3", "eval.num_envs=3")
    summary = Trainer(cfg, tmp_path).run()
    rows = (tmp_path / "eval.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert [r.split(",")[header.index("episodes")] for r in rows[1:]] == ["1", "1"]     # steps 120 and 240
    assert summary["eval_episodes"] == summary["best_episodes"] == 3 and summary["validation_episodes"] == 1
    assert len(Trajectories.load(tmp_path / "rollouts.traj.pt")) == 3
    assert len(Trajectories.load(tmp_path / "rollouts_best.traj.pt")) == 3
    assert summary["train_cpu_s"] > 0 and summary["eval_cpu_s"] > 0


def test_the_best_checkpoint_is_reported_with_its_own_weights_and_the_last_agent_is_restored(tmp_path):
    """Validation at step 120 keeps the weights W1 in best.pt; the weights then change (W2) and a worse score at
    step 240 keeps W1 as the best. The reported best evaluation acts with W1 (the deterministic policy prior:
    eval.mpc=false), the last with W2, and the trainer holds W2 afterwards."""
    cfg = _cfg("eval.mpc=false", "eval.episodes=2", "eval.num_envs=2")
    tr = Trainer(cfg, tmp_path)
    tr.logger = RunLogger(tmp_path, config=cfg)
    tr.counters["step"] = 120
    tr.validate()
    w1 = {k: v.clone() for k, v in tr.agent.world_model.state_dict().items()}
    with torch.no_grad():
        for p in tr.agent.world_model.parameters():
            p.add_(0.5 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    w2 = {k: v.clone() for k, v in tr.agent.world_model.state_dict().items()}
    tr.counters.update(step=240, best_score=[2.0, 2.0])    # nothing beats it: the best stays at step 120
    tr.validate()
    report = tr.evaluate()
    assert report["best"]["step"] == 120 and report["last"]["step"] == 240
    for k, v in tr.agent.world_model.state_dict().items():
        torch.testing.assert_close(v, w2[k], rtol=0, atol=0)
    best = Trajectories.load(tmp_path / "rollouts_best.traj.pt")
    last = Trajectories.load(tmp_path / "rollouts.traj.pt")
    tr.agent.world_model.load_state_dict(w1)
    again = tr.rollouts(2, mpc=False, seed=int(cfg["eval"]["seed"]))
    assert torch.equal(best["prey_pose"], again["prey_pose"])
    torch.testing.assert_close(best["action"], again["action"], rtol=0, atol=0)   # the run's files are lossless
    assert not torch.equal(last["action"], best["action"])
    tr.logger.close()


def test_validation_episodes_must_be_held_out_from_the_reported_ones():
    cfg = _cfg("eval.validation_seed=12345", "eval.seed=12345")
    with pytest.raises(ValueError, match="validation_seed"):
        check_run(cfg)
    with pytest.raises(ValueError, match="validation_episodes"):
        check_run(_cfg("eval.validation_episodes=0"))


def test_summary_reports_the_full_evaluation_not_the_validation_pass(tmp_path):
    cfg = _cfg("eval.validation_episodes=1", "eval.episodes=2", "eval.num_envs=2")
    Trainer(cfg, tmp_path).run()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["eval_step"] == summary["step"] == 240
    assert {"best_step", "best_success", "best_goal_rate", "validation_success"} <= set(summary)


def test_the_reported_evaluation_is_a_function_of_the_weights_and_its_seed(tmp_path):
    """MPC plans draw from a generator seeded by the evaluation, not the training planner's: re-evaluating the
    final checkpoint with training.evaluate on the same episodes gives the trainer's reported episodes exactly."""
    from training.evaluate import run as evaluate_run

    cfg = _cfg("eval.episodes=2", "eval.num_envs=2")
    Trainer(cfg, tmp_path / "run").run()
    ev = OmegaConf.create({"run_dir": str(tmp_path / "run"), "checkpoint": "last", "episodes": 2, "num_envs": 2,
                           "mpc": True, "seed": cfg["eval"]["seed"], "device": "cpu", "num_threads": 1,
                           "episode_mode": "terminate", "gif": False, "progress": False})
    evaluate_run(ev, tmp_path / "again")
    reported = Trajectories.load(tmp_path / "run" / "rollouts.traj.pt")
    again = Trajectories.load(tmp_path / "again" / "rollouts.traj.pt")
    assert torch.equal(reported["prey_pose"], again["prey_pose"])
    torch.testing.assert_close(reported["action"], again["action"], rtol=0, atol=0)   # the run's files: lossless
