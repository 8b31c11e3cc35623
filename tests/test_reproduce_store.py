"""The committed-run store of ``python -m study.reproduce`` end to end on ``debug=tiny`` (two arms x two seeds):
each run's light outputs are stored as it ends and never a checkpoint; a fresh clone (an empty sweep directory,
the store kept) re-trains nothing and re-makes the report from the store; a run missing from the store is the
only one trained."""
from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import pytest

from study.reproduce import main
from study.run_store import light_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
STUDY = """title: "store test: TD-MPC2 vs TISB"
store: true
seeds: [0, 1]
conditions:
  tdmpc2: [experiment=tdmpc2]
  tisb: [experiment=tisb]
contrasts:
  - [tisb, tdmpc2]
"""
LIGHT = {"eval.csv", "train.csv", "summary.json", "rollouts.traj.pt", "rollouts_best.traj.pt",
         ".hydra/config.yaml", ".hydra/overrides.yaml"}


def reproduce(study, sweep, results, *args) -> str:
    """``python -m study.reproduce <study file> debug=tiny ...`` as a user runs it; returns its output."""
    cmd = [sys.executable, "-m", "study.reproduce", str(study), "debug=tiny", f"--sweep-dir={sweep}",
           f"--results={results}", *args]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def reproduce_here(capsys, study, sweep, results, *args) -> str:
    """The same command in this process (no interpreter start-up: the default suite's budget)."""
    capsys.readouterr()
    assert main([str(study), "debug=tiny", f"--sweep-dir={sweep}", f"--results={results}", *args]) == 0
    return capsys.readouterr().out


def run_dirs(d: pathlib.Path) -> set[str]:
    return {p.parent.name for p in d.glob("*/summary.json")}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The study trained once, without its report (made in the fresh-clone test): (tmp dir, study file, results
    dir, sweep dir)."""
    tmp = tmp_path_factory.mktemp("store")
    study = tmp / "store_test.yaml"
    study.write_text(STUDY)
    out = reproduce(study, tmp / "sweep", tmp / "results", "--no-analyze")
    assert "0 committed; 4 to train" in out
    return tmp, study, tmp / "results", tmp / "sweep"


def copy_results(trained, dest: pathlib.Path) -> pathlib.Path:
    """A copy of the trained study's results (report + store), as a fresh clone has them."""
    shutil.copytree(trained[2], dest, copy_function=shutil.copy2)
    return dest


def test_store_holds_each_runs_light_outputs_and_no_checkpoint(trained):
    _, _, results, sweep = trained
    store = results / "store_test" / "runs"
    assert run_dirs(store) == run_dirs(sweep) and len(run_dirs(store)) == 4
    for run in run_dirs(store):
        assert (sweep / run / "checkpoint.pt").exists()           # the sweep has them; the store must not
        assert {str(p) for p in light_files(store / run)} == LIGHT
        assert {str(p.relative_to(store / run)) for p in (store / run).rglob("*") if p.is_file()} == LIGHT
        assert (store / run / "summary.json").read_bytes() == (sweep / run / "summary.json").read_bytes()
    assert not list(store.glob(".*.tmp"))                           # no half-copied run left behind


def test_fresh_clone_retrains_nothing_and_remakes_the_report_from_the_store(trained, tmp_path, capsys):
    results = copy_results(trained, tmp_path / "results")
    fresh = tmp_path / "sweep"                                       # a fresh clone has no outputs/
    out = reproduce_here(capsys, trained[1], fresh, results)
    assert "4 committed; 0 to train" in out and out.count("skipped, committed in the store") == 4
    assert "$ python" not in out and run_dirs(fresh) == set()        # nothing launched
    summary = json.loads((results / "store_test" / "summary.json").read_text())
    assert summary["missing"] == [] and (results / "store_test" / "report.html").exists()
    assert summary["preset"] == "cpu debug=tiny"
    for name in ("tdmpc2", "tisb"):
        cond = summary["conditions"][name]
        assert cond["seeds"] == [0, 1] and cond["env_steps"] == 240 and len(cond["metrics"]["success"]["per_seed"]) == 2
        assert set(cond["runs"]) <= run_dirs(results / "store_test" / "runs")


def _drop_one(trained, tmp_path) -> tuple[pathlib.Path, str]:
    results = copy_results(trained, tmp_path / "results")
    store = results / "store_test" / "runs"
    gone = next(r for r in sorted(run_dirs(store)) if "experiment=tisb" in r and "seed=1" in r)
    shutil.rmtree(store / gone)
    return results, gone


def test_only_the_run_missing_from_the_store_is_launched(trained, tmp_path, capsys):
    results, _ = _drop_one(trained, tmp_path)
    out = reproduce_here(capsys, trained[1], tmp_path / "sweep", results, "--dry-run")
    launched = [line for line in out.splitlines() if line.startswith("$ python")]
    assert "3 committed; 1 to train" in out and out.count("skipped, committed in the store") == 3
    assert len(launched) == 1 and " experiment=tisb debug=tiny seed=1 " in launched[0]
    assert "hydra.callbacks.store_runs.dir=" in launched[0]


def test_a_thread_count_keeps_the_study_its_store(trained, tmp_path, capsys):
    results, _ = _drop_one(trained, tmp_path)        # num_threads changes how a run computes, not what it trains
    out = reproduce_here(capsys, trained[1], tmp_path / "sweep", results, "num_threads=2", "--dry-run")
    launched = [line for line in out.splitlines() if line.startswith("$ python")]
    assert "3 committed; 1 to train" in out and "num_threads=2'" not in out     # no other results directory
    assert len(launched) == 1 and "num_threads=2" in launched[0]


@pytest.mark.slow
def test_only_the_run_missing_from_the_store_is_trained(trained, tmp_path):
    results, gone = _drop_one(trained, tmp_path)
    fresh = tmp_path / "sweep"
    reproduce(trained[1], fresh, results, "--no-analyze")
    assert run_dirs(fresh) == {gone}                                 # trained: only the missing run
    store = results / "store_test" / "runs"
    assert run_dirs(store) == run_dirs(trained[3])
    assert {str(p) for p in light_files(store / gone)} == LIGHT and not (store / gone / "checkpoint.pt").exists()


def test_export_copies_a_finished_runs_light_files_only(tmp_path):
    from study.run_store import export

    run = tmp_path / "sweep" / "experiment=tdmpc2,seed=0"
    (run / ".hydra").mkdir(parents=True)
    for f in ("eval.csv", "train.csv", "rollouts.traj.pt", "checkpoint.pt", "best.pt", "run.lock", "train.log",
              ".hydra/config.yaml", ".hydra/overrides.yaml"):
        (run / f).write_text("x")
    (run / "buffer").mkdir()
    (run / "buffer" / "storage.pt").write_text("x")
    (run / "summary.json").write_text(json.dumps({"finished": False, "step": 10}))
    assert export(run, tmp_path / "store") is None and not (tmp_path / "store").exists()   # still training
    (run / "summary.json").write_text(json.dumps({"finished": True, "step": 20}))
    dest = export(run, tmp_path / "store")
    assert dest == tmp_path / "store" / run.name
    assert {str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file()} == {
        "eval.csv", "train.csv", "rollouts.traj.pt", "summary.json", ".hydra/config.yaml", ".hydra/overrides.yaml"}
    assert light_files(run)[-1] == pathlib.Path("summary.json")    # copied last
    assert export(run, tmp_path / "store") == dest                 # a second export replaces the first


def test_paper_regime_study_launches_balanced_chunks_into_its_store():
    from study.reproduce import condition_overrides, condition_seeds, load_study, sweep_commands

    study = load_study("paper_regime")
    assert study["preset"] == "regime" and study["store"] is True
    seeds = condition_seeds(study)
    assert all(seeds[n] == list(range(10)) for n in ("tdmpc2", "vp_tdmpc2", "tisb", "vp"))
    assert seeds["tdmpc2_seeds10_19"] == list(range(10, 20)) and study["negative_control"][1] == "tdmpc2"
    conds = condition_overrides(study, "regime", [])
    assert "value.grid_size=4" in conds["vp"] and "value.grid_size=4" not in conds["tisb"]
    cmds = [" ".join(c[3:]) for c in sweep_commands(conds, seeds, "/x", "local", pathlib.Path("/s"), 2)]
    assert len(cmds) == 15 and all(c.endswith("++hydra.callbacks.store_runs.dir=/s") for c in cmds)
    assert "experiment=tdmpc2,tisb seed=0,1 " in cmds[0] and "experiment=vp_tdmpc2,vp seed=0,1 " in cmds[1]
    assert "experiment=tdmpc2 seed=10,11 " in cmds[2] and "seed=8,9 " in cmds[12]   # seed-chunk by seed-chunk


def test_seeds_per_launch_0_puts_every_seed_of_a_group_in_one_multirun(capsys, tmp_path):
    """For a cluster, where a multirun's jobs all run at once: paper_regime in 3 multiruns, not 15 (an empty sweep
    directory and store: the checkout's own runs in progress or finished must not change the plan)."""
    from study.reproduce import main

    assert main(["paper_regime", "--dry-run", "--seeds-per-launch", "0", "--launcher", "slurm",
                 "--store", str(tmp_path / "store"), "--sweep-dir", str(tmp_path / "sweep")]) == 0
    cmds = [line for line in capsys.readouterr().out.splitlines() if line.startswith("$ ")]
    assert len(cmds) == 3 and all("hydra/launcher=slurm" in c for c in cmds)
    assert "experiment=tdmpc2,tisb seed=0,1,2,3,4,5,6,7,8,9 " in cmds[0]
    with pytest.raises(SystemExit):
        main(["paper_regime", "--dry-run", "--seeds-per-launch", "-1"])


def test_remake_leaves_the_committed_results_as_they_are(tmp_path, monkeypatch, capsys):
    """``--remake`` re-makes a copy under outputs/remake/ (the clone's results/ untouched); ``--overwrite-results``
    re-makes results/<study>/ in place."""
    import analysis.study
    import study.reproduce as R

    made = []
    monkeypatch.setattr(analysis.study, "remake_study", lambda study, old, out, *a, **k: made.append(out))
    monkeypatch.setattr(R, "REMAKE_DIR", tmp_path / "outputs" / "remake")
    committed = ROOT / "results" / "ablation"
    before = {p: p.read_bytes() for p in committed.rglob("*") if p.is_file()}
    assert main(["ablation", "--remake"]) == 0
    assert made == [tmp_path / "outputs" / "remake" / "ablation"]
    copy = made[0]
    assert (copy / "summary.json").read_bytes() == (committed / "summary.json").read_bytes()
    assert {p: p.read_bytes() for p in committed.rglob("*") if p.is_file()} == before
    assert main(["ablation", "--remake", "--overwrite-results"]) == 0
    assert made[1] == committed


def test_a_study_names_its_pilot_among_its_seeds(tmp_path):
    """paper_regime's pilot is vp_tdmpc2's first two seeds; a pilot or a hardware note naming what the study does
    not have stops with a message."""
    from study.reproduce import load_study

    study = load_study("paper_regime")
    assert study["pilot"] == {"vp_tdmpc2": [0, 1]} and set(study["hardware_not_recorded"]) == {"tdmpc2", "tisb"}
    for bad, match in (("pilot: {vp: [42]}", "pilot must map"), ("pilot: {nope: [0]}", "pilot must map"),
                       ("hardware_not_recorded: {nope: x}", "unknown condition")):
        path = tmp_path / "bad.yaml"
        path.write_text(f"seeds: [0, 1]\nconditions:\n  vp: [experiment=vp]\n{bad}\n")
        with pytest.raises(SystemExit, match=match):
            load_study(str(path))


def test_a_remake_composes_the_evaluation_of_runs_whose_overrides_were_renamed_since():
    """results/amplification's runs stored buffer.options.amplification=..., a key renamed since: the re-make
    composes the study's current overrides at the summary's preset, the same episodes (eval seed and count)."""
    from study.reproduce import ROOT, eval_setup, load_study, remake_eval_setup

    old = json.loads((ROOT / "results" / "amplification" / "summary.json").read_text())
    env, ev = remake_eval_setup(load_study("amplification"), old)
    ref_env, ref_ev = eval_setup(["preset=cpu", "experiment=tisb"])
    assert (ev["seed"], ev["episodes"]) == (ref_ev["seed"], ref_ev["episodes"]) and env == ref_env
