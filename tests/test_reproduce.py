"""``python -m study.reproduce`` end to end on a seconds-long study: the sweep, the skip of finished runs on a
second launch, and results/<study>/ in the documented form; plus the seed-level statistics."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from analysis.study import iqm_curve, override_map
from study.reproduce import condition_overrides, condition_seeds, load_study, sweep_commands

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_reproduce_smoke_study_end_to_end(tmp_path):
    sweep, results = tmp_path / "runs", tmp_path / "results"
    cmd = [sys.executable, "-m", "study.reproduce", "smoke", "debug=tiny", f"--sweep-dir={sweep}",
           f"--results={results}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    runs = sorted(p.parent.name for p in sweep.glob("*/summary.json"))
    assert len(runs) == 6 and all("preset=cpu" in r and "debug=tiny" in r for r in runs)
    out = results / "smoke"
    summary = json.loads((out / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"summary.json holds {c}"))
    assert set(summary["conditions"]) == {"tdmpc2", "tisb", "tdmpc2_again"} and summary["missing"] == []
    assert summary["conditions"]["tdmpc2_again"]["seeds"] == [2, 3] and summary["preset"] == "cpu debug=tiny"
    for name in ("tdmpc2", "tisb"):
        cond = summary["conditions"][name]
        assert cond["seeds"] == [0, 1] and cond["env_steps"] == 240
        for m in ("success", "goal_rate", "puffs", "overlap_jaccard", "occupancy_intersection", "waiting",
                  "wall_following", "episode_length", "space_explored"):
            entry = cond["metrics"][m]
            assert set(entry) >= {"mean", "ci", "n"} and len(entry["per_seed"]) == 2
        assert set(cond["metrics_best"]) == set(cond["metrics"])        # the best checkpoint's evaluation too
    from training.evaluate import _checkpoint_of, load_agent

    assert all((sweep / r / "best.pt").exists() and (sweep / r / "rollouts_best.traj.pt").exists() for r in runs)
    assert load_agent(sweep / runs[0], checkpoint="best")[1] is not None
    with pytest.raises(ValueError):
        _checkpoint_of(sweep / runs[0], "middle")
    assert set(summary["controls"]) == {"still", "straight", "random", "cautious"}
    assert summary["controls"]["still"]["metrics"]["success"]["ci"] is None   # one sample: no interval
    assert summary["mice"]["n_episodes"] == 2 and summary["mice"]["warning"]
    assert summary["gate"]["tdmpc2"]["passed"] is False                  # 240 steps: not the paper's regime
    tisb = [c for c in summary["contrasts"] if c["a"] == "tisb" and c["b"] == "tdmpc2"]
    assert tisb and all(c["p_permutation"] is None or c["p_permutation"] >= 1 / 3 for c in tisb)  # 2 v 2 seeds
    assert any(c["negative_control"] for c in summary["contrasts"])
    for f in ("README.md", "report.html", "figures/learning_curves.png", "figures/density.png"):
        assert (out / f).exists(), f
    readme = (out / "README.md").read_text()
    assert "study.reproduce smoke" in readme and "CPU load" in readme and "commit" in readme
    assert "Competence gate" in readme and "Power" in readme and "control: still" in readme
    html = (out / "report.html").read_text()
    assert "Contrasts" in html and "Competence gate" in html     # the report carries the same tables
    # a different preset never silently replaces committed results: it goes next to the runs
    before_summary = (out / "summary.json").read_bytes()
    subprocess.run([*cmd[:4], "--analyze-only", f"--sweep-dir={sweep}", f"--results={results}"], cwd=ROOT,
                   check=True, capture_output=True)                     # preset cpu without debug=tiny
    assert json.loads((sweep / "results" / "smoke" / "summary.json").read_text())["preset"] == "cpu"
    assert (out / "summary.json").read_bytes() == before_summary
    # a second launch skips the finished runs without starting a process and leaves them untouched
    before = {r: (sweep / r / "summary.json").read_bytes() for r in runs}
    log = (sweep / "reproduce.log").read_text()
    again = subprocess.run(cmd + ["--no-analyze"], cwd=ROOT, check=True, capture_output=True, text=True).stdout
    assert again.count("skipped, finished in the sweep directory") == 6 and "0 to train" in again, again
    assert (sweep / "reproduce.log").read_text() == log
    assert {r: (sweep / r / "summary.json").read_bytes() for r in runs} == before


def test_sweep_commands_group_one_key_sweeps_and_share_runs():
    study = load_study("tisb_sweep")
    conds = condition_overrides(study, "cpu", [])
    cmds = [" ".join(c[3:]) for c in sweep_commands(conds, condition_seeds(study), "/x", "local")]
    assert any("buffer.sampler.fraction=0.0,0.25,0.75,1.0" in c for c in cmds)
    assert any(c.endswith("preset=cpu experiment=tisb seed=0,1,2 progress=false hydra.sweep.dir=/x") for c in cmds)
    ablation = condition_overrides(load_study("ablation"), "cpu", [])
    assert ablation["tisb"] == conds["f0.50"]                      # the same runs in both studies
    assert "value.grid_size=4" in ablation["vp_tdmpc2"] and "value.grid_size=4" not in ablation["tisb"]
    # the negative control: the baseline's overrides on its own seeds, a multirun of its own
    abl = load_study("ablation")
    assert abl["negative_control"] == ["tdmpc2_seeds345", "tdmpc2"]
    assert ablation["tdmpc2_seeds345"] == ablation["tdmpc2"]
    cmds = [" ".join(c[3:]) for c in sweep_commands(ablation, condition_seeds(abl), "/x", "local")]
    assert sum("experiment=tdmpc2 seed=3,4,5" in c for c in cmds) == 1
    assert sum("experiment=tdmpc2,per,tisb,smirl_latent,smirl seed=0,1,2" in c for c in cmds) == 1


def test_seed_statistics():
    curve = iqm_curve([{0: 0.0, 10: 1.0}, {0: 0.2, 10: 0.8}, {0: 0.1, 10: 0.9}])
    assert curve["step"] == [0, 10] and curve["iqm"] == pytest.approx([0.1, 0.9])
    assert override_map(["seed=0", "progress=false", "a.b=1e-3"]) == {"seed": 0.0, "a.b": 0.001}


def test_a_swept_boolean_finds_its_run(tmp_path):
    """A multirun over ``agent.compile=false,true`` stores ``agent.compile=False``: the study's ``false`` finds it."""
    from analysis.study import find_runs

    run = tmp_path / "agent.compile=False,seed=0"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("- agent.compile=False\n- seed=0\n- progress=False\n")
    found = find_runs({"eager": ["agent.compile=false"], "compiled": ["agent.compile=true"]}, [0], tmp_path)
    assert found == {"eager": {0: run}, "compiled": {0: None}}
    assert override_map(["a=NULL", "b='False'", "c=x"]) == {"a": "null", "b": "False", "c": "x"}  # quoted: a string


def test_load_stats_read_every_sample_of_the_logs_and_the_sampling_interval(tmp_path):
    from analysis.study import _load_stats

    log = tmp_path / "load.log"
    log.write_text("".join(f"{1000 + 30 * i} {load} 1.0 1.0\n" for i, load in enumerate([9.0, 2.0, 3.0, 9.0])))
    line = _load_stats(log)
    assert line == "1-min load average sampled every 30 s while the runs trained: mean 5.75, max 9.00 on " \
                   f"{os.cpu_count()} cores (4 samples)"
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert _load_stats(empty) == "no load samples in the load log"
    later = tmp_path / "later.log"                                   # a second sitting's log, read with the first
    later.write_text("1150 4.0 1.0 1.0\n1120 6.0 1.0 1.0\n")
    line = _load_stats([later, log])
    assert "sampled every 30 s" in line and "mean 5.50" in line and "max 9.00" in line and "(6 samples)" in line


def test_a_remade_report_times_its_runs_from_their_records_not_their_file_times(tmp_path):
    """The wall-clock and CPU-load lines of a re-made report come from the stored runs' summary.json (wall_s) and
    eval.csv (eval_s) and the load log: a copy of a committed study's runs gives its README's lines, and touching
    every file to other times (as a checkout or a copy does) gives the same lines again."""
    import random
    import shutil

    from analysis.study import _load_stats, _read_eval, run_timing, timing_line

    study = pathlib.Path(__file__).resolve().parents[1] / "results" / "vp_vs_tdmpc2"
    runs = tmp_path / "runs"
    shutil.copytree(study / "runs", runs)
    shutil.copy(study / "load.log", tmp_path / "load.log")

    def lines():
        timing = [run_timing(r, _read_eval(r)) for r in sorted(runs.iterdir())]
        return [timing_line(timing), f"* CPU load: {_load_stats(tmp_path / 'load.log')}"]

    first = lines()
    assert set(first) <= set((study / "README.md").read_text().splitlines())   # the committed report's lines
    rng = random.Random(0)
    for f in [tmp_path / "load.log", *runs.rglob("*")]:
        t = rng.uniform(1.0e9, 2.0e9)
        os.utime(f, (t, t))
    assert lines() == first
