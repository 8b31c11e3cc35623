"""The learning-curve figure of a run: eval.csv's validation passes (in step order) and, once finished, the reported
evaluation of summary.json; nothing is drawn before the first pass."""
from __future__ import annotations

import json

from PIL import Image

from analysis.learning_curve import learning_curve_figure, read_curve, run_dirs_under, _reported

EVAL = """step,success,goal_rate,puffs,return,steps_to_goal,median_steps_to_goal,length,eval_s,episodes,wall_s,updates
240,0.5,1.0,0.5,0.4,12.0,11.0,12.0,1.0,2,10.0,60
120,0.0,0.5,1.5,-0.9,30.0,30.0,30.0,1.0,2,5.0,30
"""


def _run(tmp_path, finished: bool):
    d = tmp_path / "experiment=tdmpc2,seed=0"
    d.mkdir()
    (d / "eval.csv").write_text(EVAL)
    (d / "summary.json").write_text(json.dumps({"finished": finished, "step": 240, "eval_step": 240,
                                                "eval_success": 0.6, "eval_goal_rate": 1.0, "eval_puffs": 0.4,
                                                "eval_return": 0.5, "best_step": 240, "best_success": 0.6}))
    return d


def test_the_curve_is_read_in_step_order_with_the_reported_evaluation(tmp_path):
    d = _run(tmp_path, finished=True)
    curve = read_curve(d)
    assert curve["step"] == [120.0, 240.0] and curve["success"] == [0.0, 0.5] and curve["puffs"] == [1.5, 0.5]
    rep = _reported(d)
    assert rep["last"] == (240.0, {"success": 0.6, "goal_rate": 1.0, "puffs": 0.4, "return": 0.5})
    assert rep["best"] == (240.0, {"success": 0.6})
    path = learning_curve_figure({"tdmpc2 seed 0": d}, tmp_path / "fig" / "curve.png")
    assert path == tmp_path / "fig" / "curve.png" and Image.open(path).size[0] > 800
    assert run_dirs_under([tmp_path]) == [d]


def test_an_unfinished_run_shows_no_reported_point_and_an_empty_one_no_figure(tmp_path):
    d = _run(tmp_path, finished=False)
    assert _reported(d) == {}
    assert learning_curve_figure({"a": d}, tmp_path / "a.png").is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert read_curve(empty)["step"] == [] and learning_curve_figure({"e": empty}, tmp_path / "e.png") is None
    assert not (tmp_path / "e.png").exists()
