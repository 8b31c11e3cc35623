"""The pilot report (:mod:`study.pilot`): per-run gates, the count of finished runs that pass, unfinished runs
shown but never counted; on the committed paper_regime pilot and on synthetic runs."""
from __future__ import annotations

import json
import pathlib

import pytest

from study.pilot import controls_report, gate_anchor, main, report

ROOT = pathlib.Path(__file__).resolve().parents[1]
PILOT = ROOT / "results" / "paper_regime" / "pilot" / "runs"


def _run(tmp: pathlib.Path, name: str, success: list[float], steps: list[float], done: bool = True) -> pathlib.Path:
    run = tmp / name
    run.mkdir()
    rows = ["step,success,goal_rate,puffs,median_steps_to_goal,episodes"]
    rows += [f"{(i + 1) * 10000},{s},1.0,0.1,{t},20" for i, (s, t) in enumerate(zip(success, steps))]
    (run / "eval.csv").write_text("\n".join(rows) + "\n")
    if done:
        (run / "summary.json").write_text(json.dumps({
            "finished": True, "wall_s": 100.0, "train_cpu_s": 80.0, "eval_cpu_s": 20.0, "eval_success": success[-1],
            "eval_goal_rate": 1.0, "eval_puffs": 0.1, "eval_median_steps_to_goal": steps[-1], "best_success": 0.9,
            "best_goal_rate": 1.0, "best_puffs": 0.0, "best_median_steps_to_goal": 8.0, "best_step": 20000}))
    return run


def test_the_committed_pilot_fails_the_gate_in_both_finished_seeds():
    text = report(sorted(PILOT.glob("tdmpc2_seed*")))
    assert "0 of 2 finished runs pass" in text and "1 not finished" in text
    assert "success 0.48" in text and text.count("**not passed**") == 3   # two seeds and the seed mean


def test_the_model_cpu_pilot_passes_the_anchored_gate_not_the_fixed_one():
    runs = sorted((PILOT.parent.parent / "pilot_model_cpu" / "runs").glob("tdmpc2_seed*"))
    straight = gate_anchor(runs[0])
    assert abs(straight - 0.60) < 1e-6                       # the straight runner on the 20 validation episodes
    text = report(runs, straight)
    assert "2 of 2 finished runs pass" in text and "(≥ 0.50 needed; straight runner 0.60)" in text
    assert text.count("(at the fixed 0.70: not passed)") == 3                  # two seeds and the seed mean


def test_per_seed_gate_and_unfinished_runs(tmp_path):
    runs = [_run(tmp_path, "a", [0.5, 0.8, 0.75, 0.7], [12, 9, 9, 10]),       # passes: 0.75, median 9
            _run(tmp_path, "b", [0.9, 0.6, 0.6, 0.6], [8, 8, 8, 8]),           # fails on success
            _run(tmp_path, "c", [0.9, 0.9, 0.9], [8, 8, 8], done=False)]       # shown, not counted
    text = report(runs)
    assert "1 of 2 finished runs pass" in text and "1 not finished" in text
    assert "not finished: last evaluation at 30,000 env steps" in text
    assert "best checkpoint (from 20,000 env steps): success 0.90" in text
    assert "CPU: 80 s training, 20 s evaluation" in text


def test_cli_rejects_a_directory_that_is_not_a_run(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main([str(tmp_path)])
    assert "not run directories" in capsys.readouterr().err


def test_controls_run_on_the_runs_episodes(tmp_path):
    run = _run(tmp_path, "a", [0.5], [9])
    (run / ".hydra").mkdir()
    (run / ".hydra" / "overrides.yaml").write_text("- debug=tiny\n- experiment=tdmpc2\n")
    rows = [r for r in controls_report(run).splitlines() if r.startswith(("| straight", "| still"))]
    assert len(rows) == 4                                                        # validation and reported episodes
    still = [r.split(" | ") for r in rows if r.startswith("| still")]
    assert all(r[3] == "0.00" and r[4] == "0.00" for r in still)                # never moving never reaches the goal
