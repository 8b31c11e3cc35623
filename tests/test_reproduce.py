"""``python -m training.reproduce`` end to end on a seconds-long study: the sweep, the skip of finished runs on a
second launch, and results/<study>/ in the documented form; plus the seed-level statistics."""
from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from analysis.study import bootstrap_ci, contrast, iqm_curve, override_map, verdict
from training.reproduce import condition_overrides, load_study, sweep_commands

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_reproduce_smoke_study_end_to_end(tmp_path):
    sweep, results = tmp_path / "runs", tmp_path / "results"
    cmd = [sys.executable, "-m", "training.reproduce", "smoke", "debug=tiny", f"--sweep-dir={sweep}",
           f"--results={results}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    runs = sorted(p.parent.name for p in sweep.glob("*/summary.json"))
    assert len(runs) == 4 and all("preset=cpu" in r and "debug=tiny" in r for r in runs)
    out = results / "smoke"
    summary = json.loads((out / "summary.json").read_text(),
                         parse_constant=lambda c: pytest.fail(f"summary.json holds {c}"))
    assert set(summary["conditions"]) == {"tdmpc2", "tisb"} and summary["missing"] == []
    for cond in summary["conditions"].values():
        assert cond["seeds"] == [0, 1] and cond["env_steps"] == 240
        for m in ("success", "goal_rate", "puffs", "overlap_mice", "waiting", "wall_following"):
            entry = cond["metrics"][m]
            assert set(entry) >= {"mean", "ci"} and len(entry["ci"]) == 2 and len(entry["per_seed"]) == 2
    assert any(c["a"] == "tisb" and c["b"] == "tdmpc2" for c in summary["contrasts"])
    for f in ("README.md", "report.html", "metrics.json", "figures/learning_curves.png"):
        assert (out / f).exists(), f
    readme = (out / "README.md").read_text()
    assert "training.reproduce smoke" in readme and "CPU load" in readme and "commit" in readme
    # a second launch skips the finished runs and leaves them untouched
    before = {r: (sweep / r / "summary.json").read_bytes() for r in runs}
    subprocess.run(cmd + ["--no-analyze"], cwd=ROOT, check=True, capture_output=True)
    assert (sweep / "reproduce.log").read_text().count("nothing to do") == 4
    assert {r: (sweep / r / "summary.json").read_bytes() for r in runs} == before


def test_sweep_commands_group_one_key_sweeps_and_share_runs():
    study = load_study("tisb_sweep")
    conds = condition_overrides(study, "cpu", [])
    cmds = [" ".join(c[3:]) for c in sweep_commands(conds, [0, 1, 2], "/x", "local")]
    assert any("buffer.sampler.fraction=0.0,0.25,0.75,1.0" in c for c in cmds)
    assert any(c.endswith("preset=cpu experiment=tisb seed=0,1,2 progress=false hydra.sweep.dir=/x") for c in cmds)
    ablation = condition_overrides(load_study("ablation"), "cpu", [])
    assert ablation["tisb"] == conds["f0.50"]                      # the same runs in both studies
    assert "value.grid_size=4" in ablation["vp_tdmpc2"] and "value.grid_size=4" not in ablation["tisb"]


def test_seed_statistics():
    mean, (lo, hi) = bootstrap_ci([0.2, 0.4, 0.6], seed=0)
    assert mean == pytest.approx(0.4) and 0.2 <= lo < mean < hi <= 0.6
    c = contrast([1.0, 1.1, 1.2], [0.0, 0.1, 0.2])
    assert c["diff"] == pytest.approx(1.0) and c["ci"][0] > 0
    assert c["p_permutation"] == pytest.approx(0.1)                 # 2 of the 20 relabellings are as extreme
    assert verdict(c, +1) == "reproduced" and verdict(c, -1) == "contradicted"
    assert verdict(contrast([0.0, 1.0, 0.5], [0.4, 0.6, 0.5]), +1) == "inconclusive"
    curve = iqm_curve([{0: 0.0, 10: 1.0}, {0: 0.2, 10: 0.8}, {0: 0.1, 10: 0.9}])
    assert curve["step"] == [0, 10] and curve["iqm"] == pytest.approx([0.1, 0.9])
    assert math.isnan(bootstrap_ci([])[0])
    assert override_map(["seed=0", "progress=false", "a.b=1e-3"]) == {"seed": 0.0, "a.b": 0.001}
    assert np.isfinite(contrast([1, 2], [3, 4])["p_mannwhitney"])


def test_load_stats_reads_the_window_and_the_sampling_interval(tmp_path):
    from analysis.study import _load_stats

    log = tmp_path / "load.log"
    log.write_text("".join(f"{1000 + 30 * i} {load} 1.0 1.0\n" for i, load in enumerate([9.0, 2.0, 3.0, 9.0])))
    line = _load_stats(log, 1030, 1060)   # the middle two samples only
    assert "sampled every 30 s" in line and "mean 2.50" in line and "max 3.00" in line and "(2 samples)" in line
    assert _load_stats(log, 0, 10) == "no load samples in the runs' time window"
