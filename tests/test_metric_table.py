"""The metric table is the one source of the labels, units, paper values and claims: the study (its tables,
summary.json, README.md, report.html) and the report read it, no label is written a second time in their code, every
metric the code computes has a row, and a label changed in the table shows up in the study's and the report's
output."""
import dataclasses
import json
import pathlib

import pytest

from analysis import metric_table as MT
from analysis import report as R
from analysis import study as S

ROOT = pathlib.Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "ablation" / "summary.json"   # a committed study summary (read only)


def test_the_study_and_the_report_read_their_rows_from_the_table():
    assert S.study_metrics() == {k: [MT.METRIC_TABLE[k].label, MT.METRIC_TABLE[k].unit] for k in MT.with_role("study")}
    assert [(k, label) for k, label, _, _ in R.rows()] == [(k, MT.METRIC_TABLE[k].label)
                                                          for k in MT.with_role("report")]
    assert S.PAPER_MICE == MT.paper_values("mice") and S.PAPER["overlap_jaccard"] == {"tdmpc2": 0.209,
                                                                                      "vp_tdmpc2": 0.861}
    assert R.PAPER_VALUES["waiting"] == {"mice": 0.277, "rl": 0.0, "vp": 0.324}
    assert list(S.PRIMARY) == ["overlap up", "waiting up", "longer episodes", "fewer puffs"]
    assert S.CLAIMS[("vp_tdmpc2", "tdmpc2")]["episode_length_success"][0] == +1
    assert S.CEILING_CLAIMS == {"overlap_jaccard": 0.861}


def test_no_label_is_written_twice():
    """Every label lives in analysis/metric_table.py only: no consumer spells one out again."""
    for path in ("analysis/study.py", "analysis/report.py"):
        source = (ROOT / path).read_text()
        written = [m.label for m in MT.METRIC_TABLE.values() if f'"{m.label}"' in source or f"'{m.label}'" in source]
        assert not written, f"{path} writes the labels {written} again"
    labels = [m.label for m in MT.METRIC_TABLE.values()]
    assert len(set(labels)) == len(labels)


def test_the_paper_length_stands_beside_the_length_of_its_definition():
    """The paper's episode lengths are of successful episodes: beside ``episode_length_success`` only, in both."""
    assert "episode_length" not in R.PAPER_VALUES and "episode_length" not in S.PAPER
    assert R.PAPER_VALUES["episode_length_success"]["vp"] == (13.89, 14.25)
    assert "goal-reaching" in MT.METRIC_TABLE["episode_length"].label


def test_every_computed_metric_has_a_row():
    from analysis import metrics as M
    from cellworld.mouse import load_mouse
    from cellworld.world import World

    mice = load_mouse()
    world = World.load("21_05")
    keys = M.population_metrics(mice, M.reference(mice, world), world, matched_n=len(mice), draws=2).keys()
    assert set(keys) <= set(MT.METRIC_TABLE), set(keys) - set(MT.METRIC_TABLE)


def test_a_bad_row_is_refused():
    with pytest.raises(ValueError, match="unit"):
        MT.Metric("x", "furlongs", "f2", "d")
    with pytest.raises(ValueError, match="roles"):
        MT.Metric("x", "share", "pct", "d", roles=frozenset({"headline"}))
    with pytest.raises(ValueError, match="unknown role"):
        MT.with_role("headline")


@pytest.fixture
def relabelled(monkeypatch):
    new = "waiting, relabelled in the table"
    monkeypatch.setitem(MT.METRIC_TABLE, "waiting", dataclasses.replace(MT.METRIC_TABLE["waiting"], label=new))
    return new


def test_a_label_changed_in_the_table_shows_in_the_study_output(relabelled, tmp_path):
    summary = json.loads(COMMITTED.read_text())
    assert summary["metrics"]["waiting"][0] != relabelled          # the committed summary holds the old label
    S._write_outputs({"name": "ablation", "seeds": summary.get("seeds", [0])}, summary, tmp_path, "cmd", None, None,
                     {})
    readme, page = (tmp_path / "README.md").read_text(), (tmp_path / "report.html").read_text()
    assert f"| {relabelled} |" in readme and relabelled in page      # metric table and the claim's row
    assert readme.count(relabelled) >= 2
    assert S.study_metrics()["waiting"][0] == relabelled            # what a new summary.json stores


def test_a_label_changed_in_the_table_shows_in_the_report_output(relabelled, tmp_path):
    from cellworld.mouse import load_mouse

    mice = load_mouse()
    metrics = R.compute_metrics({"mice": mice, "also mice": mice}, reference="mice")
    R.write_html(metrics, {}, tmp_path / "report.html", ["mice", "also mice"], {"mice": "mice", "also mice": None},
                 {}, "t")
    page = (tmp_path / "report.html").read_text()
    assert f"<td>{relabelled} (%)</td>" in page                      # the metric row
    assert f"<dt><b>{relabelled}</b></dt>" in page                   # its definition


def test_the_readme_result_table_uses_the_table_labels():
    """The README's hand-kept metric table (the ablation's numbers) names each row by its label in the table."""
    lines = (ROOT / "README.md").read_text().splitlines()
    start = next(i for i, x in enumerate(lines) if x.startswith("| metric | paper: TD-MPC2 |"))
    rows = []
    for x in lines[start + 2:]:
        if not x.startswith("|"):
            break
        rows.append(x.split("|")[1].strip())
    labels = {m.label for m in MT.METRIC_TABLE.values()}
    assert rows and all(r in labels for r in rows), [r for r in rows if r not in labels]
