"""``python -m study.reproduce <study> --status`` on a tiny fake study: a stored run, one in progress (with a
checkpoint, and one without), an in-flight pack and runs not started, read from files only."""
import json

import pytest
import torch
import yaml

from study import reproduce
from study.status import NOT_STARTED, PACKED, RUNNING, STORED, study_status


def _run(d, overrides, seed, **files):
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([*overrides, f"seed={seed}"]))
    (d / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"total_steps": 1000, "seed": seed}))
    for name, text in files.items():
        (d / name.replace("__", ".")).write_text(text)
    return d


@pytest.fixture()
def fake_study(tmp_path):
    """Study ``tiny``: conditions a (seeds 0-2) and b (seeds 0-1), preset cpu; a/0 stored, a/1 in progress with a
    checkpoint at step 400 (200 CPU-s), b/0 in progress without one, a/2 packed in flight, b/1 not started."""
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"title": "tiny", "store": True, "seeds": [0, 1, 2],
                                    "conditions": {"a": ["experiment=tdmpc2"],
                                                   "b": {"overrides": ["experiment=tisb"], "seeds": [0, 1]}}}))
    results, sweep = tmp_path / "results", tmp_path / "sweep"
    store = results / "tiny" / "runs"
    a, b = ["preset=cpu", "experiment=tdmpc2"], ["preset=cpu", "experiment=tisb"]
    _run(store / "experiment=tdmpc2,preset=cpu,seed=0", a, 0,
         summary__json=json.dumps({"finished": True, "step": 1000, "train_cpu_s": 900.0, "eval_cpu_s": 100.0}))
    running = _run(sweep / "experiment=tdmpc2,preset=cpu,seed=1", a, 1,
                   train__csv="step,loss,wall_s\n200,0.1,50.0\n500,0.1,125.0\n")
    torch.save({"counters": {"step": 400, "train_cpu_s": 200.0,
                             "hardware_segments": [{"from_step": 0, "hardware": "CPU X (avx2)"},
                                                   {"from_step": 300, "hardware": "CPU Y (avx512f)"}]},
                "agent": {"w": torch.zeros(3)}}, running / "checkpoint.pt")
    _run(sweep / "experiment=tisb,preset=cpu,seed=0", b, 0, train__csv="step,wall_s\n100,30.0\n",
         train__log="hardware: CPU Z (avx2)\nstep 100\n")
    (results / "tiny" / "inflight" / "experiment=tdmpc2,preset=cpu,seed=2").mkdir(parents=True)
    return path, results, sweep


def test_status_rows(fake_study):
    path, results, sweep = fake_study
    study = reproduce.load_study(str(path))
    conds = reproduce.condition_overrides(study, "cpu", [])
    rows = {(r["condition"], r["seed"]): r for r in study_status(conds, reproduce.condition_seeds(study), sweep,
                                                                 results / "tiny" / "runs",
                                                                 results / "tiny" / "inflight")}
    assert {k: r["status"] for k, r in rows.items()} == {("a", 0): STORED, ("a", 1): RUNNING, ("a", 2): PACKED,
                                                         ("b", 0): RUNNING, ("b", 1): NOT_STARTED}
    assert rows[("a", 0)]["cpu_s"] == 1000.0 and rows[("a", 0)]["cpu_s_left"] == 0.0
    run = rows[("a", 1)]
    assert (run["step"], run["checkpoint_step"], run["total_steps"]) == (500, 400, 1000)
    assert run["rate_kind"] == "cpu" and run["cpu_s_left"] == pytest.approx((1000 - 500) * 200.0 / 400)
    assert run["hardware"] == "CPU X (avx2) from step 0; CPU Y (avx512f) from step 300"
    nock = rows[("b", 0)]   # no checkpoint: the wall-clock rate of train.csv, the log's hardware
    assert nock["checkpoint_step"] is None and nock["rate_kind"] == "wall" and nock["hardware"] == "CPU Z (avx2)"
    assert nock["cpu_s_left"] == pytest.approx(900 * 0.3)
    assert rows[("a", 2)]["cpu_s_left"] == 1000.0                     # a's stored run
    assert rows[("b", 1)]["cpu_s_left"] == 1000.0 and "~" in rows[("b", 1)]["estimate"]   # no b stored: the study's


def test_status_command(fake_study, capsys):
    path, results, sweep = fake_study
    assert reproduce.main([str(path), "--status", "--sweep-dir", str(sweep), "--results", str(results)]) == 0
    out = capsys.readouterr().out
    assert "in progress (packed)" in out and "not started" in out
    total = (500 * 0.5 + 900 * 0.3 + 1000 + 1000) / 3600
    assert (f"tiny: 1/5 runs done, 2 in progress, 1 in progress (packed), 1 not started; projected CPU time left "
            f"{total:.1f} CPU-h") in out
    assert not (sweep / "reproduce.log").exists()            # nothing launched


def test_status_on_a_fresh_clone(fake_study, tmp_path, capsys):
    """No sweep directory at all (a fresh clone has no outputs/): the stored runs and the rest, not started."""
    path, results, _ = fake_study
    assert reproduce.main([str(path), "--status", "--sweep-dir", str(tmp_path / "none"), "--results",
                           str(results)]) == 0
    out = capsys.readouterr().out
    assert "tiny: 1/5 runs done, 0 in progress, 1 in progress (packed), 3 not started" in out
    assert not (tmp_path / "none").exists()
