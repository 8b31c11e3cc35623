"""``members=M`` (training.members): M seeds in one process, their updates stacked (vmap), each a normal run.

Tolerance: 1e-5, absolute or relative (the larger), on losses, metrics, priorities, parameters and Adam moments —
float rounding of the batched kernels (the gradient norm, a sum over 1M squares, is e.g. 5.666075 against
5.666059); the stacked update is otherwise the separate updates' arithmetic. Whole runs are compared with
the policy prior acting (``agent.train_mpc=false eval.mpc=false``): with MPPI acting a rounding-level difference
in a weight can flip which sampled plan wins, after which two runs of one seed differ as two seeds do (the
stacked update is the same; only acting amplifies its rounding).
"""
from __future__ import annotations

import csv
import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import torch
from tensordict import TensorDict

from training.agents.stacked_tdmpc2 import StackedTDMPC2
from training.members import MemberRNG, member_dirs
from study.reproduce import load_study, member_chunks, sweep_commands
from training.train import run_id

from tests.test_tdmpc2_agent import SETTINGS, build_agent

ROOT = pathlib.Path(__file__).resolve().parents[1]
TRAIN = [sys.executable, "-m", "training.train"]
ATOL = RTOL = 1e-5
#: a whole debug=tiny run, acting with the policy prior (see the module docstring), checkpoints every 60 steps
RUN = ["debug=tiny", "total_steps=360", "checkpoint.every=60", "eval.every=120", "agent.train_mpc=false",
       "eval.mpc=false", "progress=false"]


def _batch(seed: int, b: int = 8, h: int = 3) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.rand(*s, generator=g)  # noqa: E731
    return TensorDict({"observation": r(b, h, 10), "action": r(b, h, 3),
                       "next": {"observation": r(b, h, 10), "reward": r(b, h, 1),
                                "terminated": torch.zeros(b, h, 1, dtype=torch.bool)}}, [b, h])


def _rng(seed: int) -> MemberRNG:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return MemberRNG()


def test_stacked_update_equals_separate_updates():
    """Three stacked updates of 3 members (dropout on: the global generator's masks too) give each member the
    metrics, TD errors, weights and Adam moments of its own agent's updates on the same batches."""
    model, agent_cfg, value, _ = SETTINGS["official"]          # model.dropout 0.01
    seeds = [0, 1, 2]
    separate = [build_agent(model, agent_cfg, value, seed=s) for s in seeds]
    members = [build_agent(model, agent_cfg, value, seed=s) for s in seeds]
    stack = StackedTDMPC2(members)
    rngs, own_rngs = [_rng(100 + s) for s in seeds], [_rng(100 + s) for s in seeds]
    for step in range(3):
        batches = [_batch(10 * step + m) for m in range(len(seeds))]
        expected = []
        for agent, rng, batch in zip(separate, own_rngs, batches):
            with rng:
                expected.append(agent.update(batch.clone()))
        mine = [b.clone() for b in batches]
        got = stack.update(mine, rngs)
        for (want, want_prio), (have, have_prio), batch in zip(expected, got, mine):
            assert want.keys() == have.keys()
            for k in want:
                assert have[k] == pytest.approx(want[k], abs=ATOL, rel=RTOL), k
            torch.testing.assert_close(have_prio, want_prio, atol=ATOL, rtol=0)
            assert torch.equal(batch.get("td_error")[:, 0, 0], have_prio)      # left in the batch, as the loss does
    stack.sync_members()
    for a, b, rng, own in zip(separate, members, rngs, own_rngs):
        wa, wb = a.world_model.state_dict(), b.world_model.state_dict()
        for k in wa:
            torch.testing.assert_close(wb[k], wa[k], atol=ATOL, rtol=0, msg=k)
        for oa, ob in ((a.optim, b.optim), (a.pi_optim, b.pi_optim)):
            sa, sb = oa.state_dict()["state"], ob.state_dict()["state"]
            assert sa.keys() == sb.keys()
            for i in sa:
                assert torch.equal(sa[i]["step"], sb[i]["step"])
                for k in ("exp_avg", "exp_avg_sq"):
                    torch.testing.assert_close(sb[i][k], sa[i][k], atol=ATOL, rtol=0)
        assert torch.equal(a.loss.generator.get_state(), b.loss.generator.get_state())  # the same draws made
        assert torch.equal(rng.state, own.state)
        assert torch.equal(a.loss.scale.value, b.loss.scale.value)


def test_restack_reads_the_members_back():
    """After a resume the stack is rebuilt from the members' loaded states: their weights and Adam states."""
    model, agent_cfg, value, _ = SETTINGS["official"]
    members = [build_agent(model, agent_cfg, value, seed=s) for s in (3, 4)]
    stack = StackedTDMPC2(members)
    stack.update([_batch(1), _batch(2)], [_rng(1), _rng(2)])
    stack.sync_members()
    saved = [m.state_dict() for m in members]
    fresh = [build_agent(model, agent_cfg, value, seed=s) for s in (3, 4)]
    for agent, state in zip(fresh, saved):
        agent.load_state_dict(state)
    again = StackedTDMPC2(fresh)
    for name, p in stack.params.items():
        assert torch.equal(again.params[name], p), name
    for a, b in ((stack.optim, again.optim), (stack.pi_optim, again.pi_optim)):
        for i, s in a.state_dict()["state"].items():
            for k, v in s.items():
                assert torch.equal(b.state_dict()["state"][i][k], v)


def test_stacking_refuses_what_it_cannot_stack():
    model, agent_cfg, value, _ = SETTINGS["fork_vp"]             # the variance-penalised target
    with pytest.raises(ValueError, match="plain TD target"):
        StackedTDMPC2([build_agent(model, agent_cfg, value, seed=s) for s in (0, 1)])


def _train(*args, check=True):
    return subprocess.run([*TRAIN, *args], cwd=ROOT, capture_output=True, text=True, check=check)


def _rows(path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _assert_rows_close(a, b, skip=("wall_s", "eval_s"), atol=ATOL, rtol=RTOL):
    assert [r["step"] for r in a] == [r["step"] for r in b]
    for ra, rb in zip(a, b):
        for k in ra:
            if k in skip:
                continue
            if ra[k] in ("nan", "") or rb[k] in ("nan", ""):
                assert ra[k] == rb[k], k
            else:
                assert float(rb[k]) == pytest.approx(float(ra[k]), abs=atol, rel=rtol), (ra["step"], k)


@pytest.fixture(scope="module")
def members_run(tmp_path_factory):
    """One uninterrupted members=2 run (seeds 0 and 1): its two run directories."""
    root = tmp_path_factory.mktemp("members") / "straight"
    _train(f"hydra.run.dir={root / 'seed0'}", *RUN, "members=2")
    return root / "seed0", root / "seed1"


def test_a_members_run_equals_separate_runs_of_its_seeds(members_run, tmp_path):
    """Each member's directory is a normal run of its seed (config, overrides, outputs) whose learning curves and
    reported evaluation equal a separate run's of that seed to the tolerance."""
    for seed, run in enumerate(members_run):
        alone = tmp_path / f"seed{seed}"
        _train(f"hydra.run.dir={alone}", *RUN, f"seed={seed}")
        stored = (run / ".hydra" / "config.yaml").read_text()
        assert f"\nseed: {seed}\n" in stored and "\nmembers: 2\n" in stored
        assert f"- seed={seed}" in (run / ".hydra" / "overrides.yaml").read_text() or seed == 0
        for name in ("train.csv", "eval.csv"):
            _assert_rows_close(_rows(alone / name), _rows(run / name))
        a, b = (json.loads((d / "summary.json").read_text()) for d in (alone, run))
        assert b["finished"] and b["step"] == a["step"] == 360 and b["updates"] == a["updates"]
        for k in a:
            if k.startswith(("eval_", "best_", "validation_")) and not k.endswith("_s"):   # not the timings
                assert b[k] == pytest.approx(a[k], abs=ATOL, rel=RTOL, nan_ok=True), k


def test_members_kill_and_resume_is_exact(members_run, tmp_path):
    """Ctrl-C checkpoints every member (or, inside a validation pass, keeps their last checkpoints); the same
    command resumes both and their CSVs equal the uninterrupted members run's."""
    cut = tmp_path / "cut"
    cmd = [*TRAIN, f"hydra.run.dir={cut / 'seed0'}", *RUN, "members=2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not (cut / "seed1" / "checkpoint.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert (cut / "seed1" / "checkpoint.pt").exists()
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 128 + signal.SIGINT, err
    assert "Traceback" not in err and ("every member's checkpoint saved" in err or "no new checkpoints" in err), err
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.count("resuming") == 2, out
    for straight, resumed in zip(members_run, (cut / "seed0", cut / "seed1")):
        for name in ("train.csv", "eval.csv"):
            _assert_rows_close(_rows(straight / name), _rows(resumed / name), atol=0.0, rtol=0.0)


def test_a_study_condition_with_members_runs_through_the_study_command(tmp_path):
    """``members: 2`` in a study: one process trains both seeds into the directories separate runs would have;
    the report finds both, and a second launch skips them."""
    study = tmp_path / "duo.yaml"
    study.write_text("title: members smoke\nscratch: true\nseeds: [0, 1]\n"
                     "conditions:\n  tdmpc2: {overrides: [experiment=tdmpc2], members: 2}\n")
    sweep, results = tmp_path / "runs", tmp_path / "results"
    cmd = [sys.executable, "-m", "study.reproduce", str(study), "debug=tiny", f"--sweep-dir={sweep}",
           f"--results={results}"]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    log = (sweep / "reproduce.log").read_text()
    assert log.count("$ python") == 1 and "members=2" in log and "seed=0 " in log
    runs = sorted(p.parent.name for p in sweep.glob("*/summary.json"))
    assert runs == ["debug=tiny,experiment=tdmpc2,preset=cpu,seed=0", "debug=tiny,experiment=tdmpc2,preset=cpu,seed=1"]
    summary = json.loads((results / "duo" / "summary.json").read_text())
    assert summary["conditions"]["tdmpc2"]["seeds"] == [0, 1] and summary["missing"] == []
    again = subprocess.run(cmd + ["--no-analyze"], cwd=ROOT, check=True, capture_output=True, text=True).stdout
    assert again.count("skipped, finished in the sweep directory") == 2 and "0 to train" in again, again


def test_members_in_the_study_file_and_its_commands(tmp_path):
    assert member_chunks([0, 1, 2, 3, 4, 7, 9, 10], 2) == [[0, 1], [2, 3], [4], [7], [9, 10]]
    conds = {"a": ["preset=cpu", "experiment=tdmpc2"], "b": ["preset=cpu", "experiment=tisb"]}
    cmds = [" ".join(c[3:]) for c in sweep_commands(conds, [0, 1, 2, 3, 4], "/x", "local", members={"a": 2})]
    assert any("experiment=tdmpc2 members=2 seed=0,2 " in c for c in cmds)
    assert any("experiment=tdmpc2 seed=4 " in c for c in cmds)
    assert any("experiment=tisb seed=0,1,2,3,4 " in c for c in cmds)
    bad = tmp_path / "bad.yaml"
    bad.write_text("seeds: [0]\nconditions:\n  a: {overrides: [experiment=tdmpc2], members: 0}\n")
    with pytest.raises(SystemExit, match="members must be a positive integer"):
        load_study(str(bad))


def test_member_dirs_are_the_directories_of_separate_runs(tmp_path):
    ovr = ["debug=tiny", "seed=4", "members=3", "experiment=tdmpc2"]
    dirs = member_dirs(tmp_path / "debug=tiny,experiment=tdmpc2,seed=4", [4, 5, 6], ovr, sweep_dir=tmp_path,
                       exclude=["members", "progress"], job_name=run_id)
    assert [d.name for d in dirs] == [f"debug=tiny,experiment=tdmpc2,seed={s}" for s in (4, 5, 6)]
    assert member_dirs(tmp_path / "tdmpc2" / "seed4" / "t", [4, 5], ovr)[1] == tmp_path / "tdmpc2" / "seed5" / "t"
    assert member_dirs(tmp_path / "run", [0, 1], [])[1] == tmp_path / "run-seed1"
