"""The analyze entry point end to end: a tiny scripted run plus the shipped mice → report folder; a Hydra
multirun-shaped input folder grouped into conditions."""
import csv
import json
import pathlib

import pytest
from hydra import compose, initialize_config_dir

from analysis.analyze import find_rollouts, load_conditions, run
from analysis.report import SECTIONS, order_conditions, paper_column
from cellworld.trajectory import Trajectories

CONF = str(pathlib.Path(__file__).resolve().parents[1] / "conf")


def config(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="analyze", overrides=overrides)


TINY = ["default_rollouts.policies=[straight]", "default_rollouts.seeds=[0,1]", "default_rollouts.episodes_per_seed=3",
        "default_rollouts.num_envs=3", "progress=false"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return out, run(config(TINY), out)


def test_report_folder(report):
    out, _ = report
    html = (out / "report.html").read_text()
    for section in SECTIONS:
        assert section in html, section
    for key in ("density", "trajectories", "episode_length", "detection", "first_steps"):
        assert (out / "figures" / f"{key}.png").stat().st_size > 1000
        assert (out / "figures" / f"{key}.svg").is_file()
        assert f"id='{key}'" in html
    assert html.count("data:image/png;base64,") == 5  # self-contained: figures embedded
    assert "<th>mice" in html and "<th>straight" in html
    assert html.index("<th>mice") < html.index("<th>straight")  # paper order: mice first
    assert "paper: 86.0" in html and "paper: 70.0" in html and "paper: 27.7" in html
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["_meta"]["order"] == ["mice", "straight"]
    assert metrics["straight"]["n_episodes"]["value"] == 6 and metrics["straight"]["n_units"]["value"] == 2
    assert metrics["straight"]["success"]["ci_level"] == "unit"           # t-interval over the 2 seeds
    assert len(metrics["straight"]["success"]["per_unit"]) == 2
    assert metrics["mice"]["success"]["value"] == 1.0 and metrics["mice"]["success"]["low"] is None  # one population
    assert "overlap_jaccard" in metrics["straight"] and "overlap_jaccard" not in metrics["mice"]
    assert metrics["_meta"]["matched_n"] == 2                              # the 2 shipped mouse episodes
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert {r["condition"] for r in rows} == {"mice", "straight"}
    wall = next(r for r in rows if r["condition"] == "mice" and r["metric"] == "wall_following")
    assert float(wall["paper_value"]) == 0.7
    files = sorted((out / "rollouts").glob("*.traj.pt"))
    assert [f.name for f in files] == ["straight_seed0.traj.pt", "straight_seed1.traj.pt"]


def test_multirun_folder(report, tmp_path):
    out, _ = report
    # a multirun-shaped folder: two jobs, each with its .hydra/overrides.yaml and a rollout file
    for job, seed in ((0, 0), (1, 1)):
        d = tmp_path / "multirun" / str(job)
        (d / ".hydra").mkdir(parents=True)
        (d / ".hydra" / "overrides.yaml").write_text(f"- algo=straight_agent\n- seed={seed}\n")
        tr = Trajectories.load(out / "rollouts" / f"straight_seed{seed}.traj.pt")
        tr.meta["condition"] = "agent"
        tr.meta["seed"] = 100 + seed  # the run (training) seed, as training.evaluate stores it
        tr.save(d / "eval" / "rollouts.traj.pt")
    files = find_rollouts([tmp_path / "multirun"])
    assert len(files) == 2
    conds = load_conditions(files, group_by="overrides")
    assert list(conds) == ["algo=straight_agent"] and len(conds["algo=straight_agent"]) == 6
    assert sorted(set(conds["algo=straight_agent"].units())) == ["100", "101"]
    res = run(config(["inputs=[" + str(tmp_path / "multirun") + "]", "group_by=condition",
                      "progress=false"]), tmp_path / "rep")
    assert res["metrics"]["_meta"]["order"] == ["mice", "agent"]
    assert (tmp_path / "rep" / "report.html").is_file()
    with pytest.raises(FileNotFoundError):
        find_rollouts([tmp_path / "nothing_here"])


def test_order_and_paper_columns():
    names = ["random", "vp_tdmpc2", "tdmpc2", "llm", "mice", "tdmpc2_tisb", "zeta"]
    assert order_conditions(names) == ["mice", "tdmpc2", "vp_tdmpc2", "tdmpc2_tisb", "llm", "random", "zeta"]
    assert paper_column("vp_tdmpc2", "agent") == "vp" and paper_column("tdmpc2", "agent") == "rl"
    assert paper_column("anything", "mouse") == "mice" and paper_column("random", "scripted") is None


def test_a_sweep_folder_counts_each_episode_once(report, tmp_path):
    """A training sweep's run directories hold the last and the best checkpoint's evaluation of the same episodes:
    a folder search takes one per run (the last by default, the best on request), never both."""
    out, _ = report
    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        d = sweep / f"experiment=tdmpc2,seed={seed}"
        tr = Trajectories.load(out / "rollouts" / f"straight_seed{seed}.traj.pt")
        tr.meta.update(condition="tdmpc2", seed=seed)
        tr.save(d / "rollouts.traj.pt")
        tr.meta["notes"] = "best"
        tr.save(d / "rollouts_best.traj.pt")
        (d / "eval.csv").write_text(f"step,success,goal_rate,puffs,return\n120,0.{seed},1.0,0.5,0.1\n")
    last, best = find_rollouts([sweep]), find_rollouts([sweep], checkpoint="best")
    assert [f.name for f in last] == ["rollouts.traj.pt"] * 2 and [f.name for f in best] == ["rollouts_best.traj.pt"] * 2
    assert len(load_conditions(last)["tdmpc2"]) == 6                      # 2 seeds x 3 episodes, not 12
    res = run(config([f"inputs=[{sweep}]", "progress=false", "mouse.enabled=false"]), tmp_path / "rep")
    assert res["metrics"]["tdmpc2"]["n_episodes"]["value"] == 6 and res["metrics"]["tdmpc2"]["n_units"]["value"] == 2
    assert (tmp_path / "rep" / "figures" / "learning_curves.png").stat().st_size > 1000    # the runs' curves
    assert "id='learning_curves'" in (tmp_path / "rep" / "report.html").read_text()
    named = find_rollouts([sweep / "experiment=tdmpc2,seed=0" / "rollouts_best.traj.pt"])
    assert [f.name for f in named] == ["rollouts_best.traj.pt"]           # a file named as input is always kept
    with pytest.raises(ValueError, match="last or best"):
        find_rollouts([sweep], checkpoint="final")
