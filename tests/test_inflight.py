"""Runs in progress packed compactly and exactly (:mod:`study.inflight`), and runs that survive SIGKILL.

Fast: a ``debug=tiny`` checkpoint packed and unpacked into a fresh directory is the same checkpoint bit for bit
(the replay buffer regenerated from the env seed and the actions), a tampered pack is refused, the actions'
time order is recovered. Slow (subprocesses, the commands the study runs): a study run stopped half-way, packed,
continued by ``python -m study.reproduce`` on a fresh clone (the committed results only, no sweep directory)
ends as the uninterrupted run; a study run killed with SIGKILL at seeded random points three times, resumed each
time, ends as the uninterrupted run."""
from __future__ import annotations

import csv
import io
import json
import lzma
import os
import pathlib
import random
import shutil
import signal
import subprocess
import time

import pytest
import torch
from hydra import compose, initialize_config_dir

from study import inflight
from training.checkpoint import load_checkpoint
from study.reproduce import condition_overrides, condition_seeds, load_study, main, sweep_commands

ROOT = pathlib.Path(__file__).resolve().parents[1]
STUDY = """title: "in-flight test"
store: true
seeds: [0]
conditions:
  vp_tdmpc2: [experiment=vp_tdmpc2]
contrasts: []
"""
#: every run of these tests: 10 checkpoints, 5 validation passes
EXTRA = ["debug=tiny", "total_steps=600", "checkpoint.every=60", "eval.every=120"]
#: the summary's keys that measure time or the machine, not what was learnt
TIMING = {"wall_s", "train_cpu_s", "eval_cpu_s", "hardware", "hardware_segments", "eval_eval_s", "best_eval_s"}


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def _without_unread_rows(state: dict) -> dict:
    """A checkpoint with its storage cut to the rows it holds (rows past ``_len`` are never read)."""
    storage = state["rb"]["_storage"]
    n = int(storage["_len"])
    return {**state, "rb": {**state["rb"], "_storage": {**storage, "_storage": {
        k: v[:n] for k, v in storage["_storage"].items()}}}}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A debug=tiny VP-TD-MPC2 run trained in this process (terminating episodes: segments of unequal lengths)."""
    from training.train import run

    d = tmp_path_factory.mktemp("inflight") / "run"
    run(_compose("experiment=vp_tdmpc2", "value.grid_size=4", "debug=tiny"), d)
    return d


def test_pack_then_unpack_gives_the_checkpoint_bit_for_bit(tiny_run, tmp_path):
    m = inflight.pack_run(tiny_run, tmp_path / "packed")
    assert {p.name for p in (tmp_path / "packed").iterdir()} == {".hydra", inflight.PACK, inflight.MANIFEST}
    assert m["step"] == 240 and m["bytes"] == (tmp_path / "packed" / inflight.PACK).stat().st_size
    assert inflight.unpack_run(tmp_path / "packed", tmp_path / "fresh") == 240
    a, b = (load_checkpoint(d / "checkpoint.pt") for d in (tiny_run, tmp_path / "fresh"))
    assert inflight.same(_without_unread_rows(a), _without_unread_rows(b))
    best, restored = (load_checkpoint(d / "best.pt") for d in (tiny_run, tmp_path / "fresh"))
    assert best["step"] == 120 and a["counters"]["step"] == 240          # the best is not the checkpoint
    optimisers = {k for k in best["agent"] if k.endswith("optim")}
    assert optimisers == {"optim", "pi_optim"}
    targets = {k for k in best["agent"]["world_model"] if k.startswith("target_qs.")}
    assert targets and not any(k.startswith("target_qs.") for k in _packed_best(tmp_path / "packed")["world_model"])

    def read(agent):   # what evaluating the best reads: all but the optimisers' moments and the target critics
        return {k: ({e: t for e, t in v.items() if e not in targets} if k == "world_model" else v)
                for k, v in agent.items() if k not in optimisers}
    assert inflight.same({**best, "agent": read(best["agent"])}, {**restored, "agent": read(restored["agent"])})
    assert all(inflight.same(restored["agent"][k], a["agent"][k]) for k in optimisers)   # taken from the checkpoint
    assert all(inflight.same(restored["agent"]["world_model"][k], a["agent"]["world_model"][k]) for k in targets)
    assert set(restored["agent"]["world_model"]) == set(best["agent"]["world_model"])
    for name in ("train.csv", "eval.csv", ".hydra/config.yaml", ".hydra/overrides.yaml"):
        assert (tmp_path / "fresh" / name).read_text() == (tiny_run / name).read_text(), name


def _format_1(payload: dict) -> bytes:
    """A pack as format 1 wrote it: each float tensor of 64 or more elements byte-plane shuffled on its own, the
    rest as it is, in one LZMA-compressed torch.save."""
    def shuffle(t):
        if isinstance(t, torch.Tensor):
            if not t.is_floating_point() or t.numel() < 64:
                return t
            flat = t.contiguous().reshape(-1)
            return {inflight._SHUFFLED: flat.view(torch.uint8).reshape(flat.numel(), flat.element_size()).t()
                    .contiguous(), "dtype": str(t.dtype).removeprefix("torch."), "shape": list(t.shape)}
        if isinstance(t, dict):
            return {k: shuffle(v) for k, v in t.items()}
        if isinstance(t, (list, tuple)):
            return type(t)(shuffle(v) for v in t)
        return t
    buf = io.BytesIO()
    torch.save(shuffle({**payload, "format": 1}), buf)
    return lzma.compress(buf.getvalue())


def test_a_format_1_pack_still_restores_bit_for_bit(tiny_run, tmp_path):
    """A pack written before format 2 (committed by an older version) restores the same checkpoint and best.pt;
    format 2 is the smaller (the target critics XOR-ed with the online ones, byte planes grouped)."""
    inflight.pack_run(tiny_run, tmp_path / "packed")
    path = tmp_path / "packed" / inflight.PACK
    payload = inflight.decode(path.read_bytes(), path)
    wm = payload["state"]["agent"]["world_model"]
    assert inflight._online_of("target_qs.weights.0", wm) == "qs.module.net.weights.0"
    old = _format_1(payload)
    assert len(old) > path.stat().st_size
    path.write_bytes(old)
    assert inflight.decode(old, path)["format"] == 1
    assert inflight.unpack_run(tmp_path / "packed", tmp_path / "fresh") == 240
    for name in ("checkpoint.pt", "best.pt"):
        a, b = (load_checkpoint(d / name) for d in (tiny_run, tmp_path / "fresh"))
        if name == "checkpoint.pt":
            a, b = _without_unread_rows(a), _without_unread_rows(b)
        else:       # what the pack takes from the checkpoint: the optimisers' moments and the target critics
            a = {**a, "agent": {k: v for k, v in a["agent"].items() if not k.endswith("optim")}}
            b = {**b, "agent": {k: v for k, v in b["agent"].items() if not k.endswith("optim")}}
            for d in (a, b):
                d["agent"]["world_model"] = {e: t for e, t in d["agent"]["world_model"].items()
                                             if not e.startswith("target_qs.")}
        assert inflight.same(a, b), name


def test_encoding_keeps_every_bit_and_every_alias():
    """Format 2 round-trips any tensors (float and integer, NaN, -0.0, 0-dim, empty, bool), a target network's
    tensor beside its online one, and a tensor reached twice (restored as one tensor)."""
    g = torch.Generator().manual_seed(0)
    w = torch.randn(7, 9, generator=g)
    t = w + 0.01 * torch.randn(7, 9, generator=g)
    t[0, 0], t[0, 1] = float("nan"), -0.0
    shared = torch.arange(100, dtype=torch.float64)
    payload = {"format": inflight.FORMAT, "wm": {"qs.net.weights.0": w, "target_qs.weights.0": t},
               "misc": [torch.tensor(3.5), torch.zeros(0), torch.tensor([True, False]), torch.tensor(7),
                        torch.randn(3, generator=g).half(), shared, shared[10:20]], "n": 4, "s": "text"}
    back = inflight.decode(inflight.encode(payload), "test")
    assert inflight.same(payload, back)
    assert back["misc"][5] is not back["misc"][6]            # a view of it is its own tensor, the same values


def _packed_best(packed_dir) -> dict:
    """The agent entries a pack stores for its ``best.pt``."""
    return inflight.decode((packed_dir / inflight.PACK).read_bytes(), packed_dir)["best"]["file"]["agent"]


def test_a_best_checkpoint_at_the_checkpoints_step_is_not_packed_twice(tiny_run, tmp_path):
    state = load_checkpoint(tiny_run / "checkpoint.pt")
    best = {"agent": state["agent"], "config": state["config"], "step": 240, "score": [0.5, 0.5]}
    packed = inflight._pack_best(best, state)
    assert packed["file"]["agent"] == {} and inflight.same(inflight._unpack_best(packed, state), best)


def test_actions_come_back_in_time_order(tiny_run):
    """Env e's actions of step t: replayed, they give the stored rows; the order is recovered from the buffer
    alone (segments flushed by (end step, env)), here with episodes and segments of unequal lengths."""
    state = load_checkpoint(tiny_run / "checkpoint.pt")
    actions = inflight.time_ordered_actions(state)
    assert actions.shape == (2, 120, 3)
    rows = state["rb"]["_storage"]["_storage"]
    lengths = torch.unique_consecutive(rows["episode"][:int(state["rb"]["_storage"]["_len"])],
                                       return_counts=True)[1]
    assert len(set(lengths.tolist())) > 1                        # the test covers unequal segments
    assert sorted(actions.reshape(-1, 3).tolist()) == sorted(
        rows["action"][:state["rb"]["_storage"]["_len"]].tolist()
        + [r for e in range(2) for r in state["writer"]["buffer"]["action"][e, :int(state["writer"]["fill"][e])]
           .tolist()])


def test_a_tampered_pack_is_refused(tiny_run, tmp_path):
    inflight.pack_run(tiny_run, tmp_path / "packed")
    path = tmp_path / "packed" / inflight.PACK
    payload = inflight.decode(path.read_bytes(), path)
    payload["actions"][1, 7] = 1.0 - payload["actions"][1, 7]    # one action of one step: a different buffer
    path.write_bytes(inflight.encode(payload))
    with pytest.raises(inflight.InflightError, match="does not match the packed checksum"):
        inflight.unpack_run(tmp_path / "packed", tmp_path / "fresh")
    assert not (tmp_path / "fresh" / "checkpoint.pt").exists()    # nothing half-restored
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(inflight.InflightError, match="not a readable packed state"):
        inflight.unpack_run(tmp_path / "packed", tmp_path / "fresh")


def test_a_wrapped_buffer_is_refused(tiny_run):
    state = load_checkpoint(tiny_run / "checkpoint.pt")
    state["writer"]["rows_written"] += 100                       # rows overwritten: their actions are gone
    with pytest.raises(inflight.InflightError, match="wrapped around"):
        inflight.time_ordered_actions(state)


# ---------------------------------------------------------------------------------------------- end to end
#: one exec per launch (the MKL shim re-executes once, modules/mkl_path.py): the same kernels in every run here
ENV = {**os.environ, "MICEBENCH_MKL_AVX512": "0"}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The study file, the multirun command the study launches (as ``study.reproduce`` builds it) for a sweep
    directory and store, and the run trained once by it without interruption → (file, command, run dir)."""
    tmp = tmp_path_factory.mktemp("inflight_study")
    path = tmp / "inflight_test.yaml"
    path.write_text(STUDY)
    spec = load_study(str(path))
    conds = condition_overrides(spec, "cpu", EXTRA)

    def command(sweep, store):
        return sweep_commands(conds, condition_seeds(spec), sweep, "basic", store)[0]
    subprocess.run(command(tmp / "straight", tmp / "straight_store"), cwd=ROOT, env=ENV, check=True,
                   capture_output=True)
    return path, command, _only_run(tmp / "straight")


def _train(cmd) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)    # its own process group: SIGKILL reaches every child


def _run_in(sweep: pathlib.Path) -> pathlib.Path | None:
    return next((p.parent.parent for p in sweep.glob("*/.hydra/overrides.yaml")), None)


def _only_run(sweep: pathlib.Path) -> pathlib.Path:
    runs = [p.parent.parent for p in sweep.glob("*/.hydra/overrides.yaml")]
    assert len(runs) == 1, runs
    return runs[0]


def _learnt(run: pathlib.Path) -> tuple:
    """What a run learnt and reported: its summary and eval.csv less times and machine, its final weights."""
    summary = {k: v for k, v in json.loads((run / "summary.json").read_text()).items() if k not in TIMING}
    with open(run / "eval.csv") as f:
        curve = [{k: v for k, v in row.items() if k not in ("eval_s", "wall_s")} for row in csv.DictReader(f)]
    ckpt = load_checkpoint(run / "checkpoint.pt")
    return summary, curve, ckpt["agent"]["world_model"], ckpt["counters"]["step"]


def _assert_same_run(a: pathlib.Path, b: pathlib.Path) -> None:
    sa, ca, wa, step_a = _learnt(a)
    sb, cb, wb, step_b = _learnt(b)
    assert sa["finished"] and sa == sb
    assert ca == cb and len(ca) == 5
    assert step_a == step_b == 600
    assert inflight.same(wa, wb)                                  # every weight bit for bit


def _kill_after_checkpoint(proc, sweep: pathlib.Path, since: float, delay: float, timeout=180.0) -> None:
    """SIGKILL ``proc``'s process group ``delay`` s after its run first writes a checkpoint at or after ``since``."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        run = _run_in(sweep)
        if run is not None and (run / "checkpoint.pt").exists() and (run / "checkpoint.pt").stat().st_mtime >= since:
            break
        time.sleep(0.02)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


@pytest.mark.slow  # ~40 s on an idle 2-core machine (a multirun subprocess per launch)
def test_packed_run_continues_on_a_fresh_clone_as_if_uninterrupted(study, tmp_path, monkeypatch):
    path, command, straight = study
    monkeypatch.setenv("MICEBENCH_MKL_AVX512", "0")              # main() below launches the same command
    sweep, results = tmp_path / "sweep", tmp_path / "results"
    _kill_after_checkpoint(_train(command(sweep, results / "inflight_test" / "runs")), sweep, 0.0, 0.0)
    step = load_checkpoint(_only_run(sweep) / "checkpoint.pt")["counters"]["step"]   # the job ended; machine lost
    assert 0 < step < 600
    args = [str(path), *EXTRA, f"--sweep-dir={sweep}", f"--results={results}", "--launcher=basic"]
    assert main([*args, "--pack-inflight"]) == 0
    packed = results / "inflight_test" / inflight.INFLIGHT / _only_run(sweep).name
    assert inflight.packed_step(packed) == step and (packed / inflight.PACK).is_file()
    clone = tmp_path / "clone"                                    # a fresh clone: the committed results, no outputs
    shutil.copytree(results, clone / "results")
    assert main([str(path), *EXTRA, f"--sweep-dir={clone / 'outputs'}", f"--results={clone / 'results'}",
                 "--launcher=basic", "--no-analyze"]) == 0
    continued = _only_run(clone / "outputs")
    assert json.loads((continued / "summary.json").read_text())["hardware_segments"][1]["from_step"] == step
    _assert_same_run(straight, continued)
    assert (clone / "results" / "inflight_test" / "runs" / continued.name / "summary.json").exists()
    assert not (clone / "results" / "inflight_test" / inflight.INFLIGHT / continued.name).exists()  # stored: dropped


@pytest.mark.slow  # ~50 s on an idle 2-core machine (four launches of the study's multirun command)
def test_sigkill_at_random_points_resumes_exactly(study, tmp_path):
    """SIGKILL at seeded random moments (after each launch's first new checkpoint, a uniform delay: inside an
    update, an evaluation or a checkpoint write), three times; the fourth launch finishes. A killed process leaves
    its run.lock file behind: the next launch must take it."""
    _, command, straight = study
    rng = random.Random(33)
    sweep = tmp_path / "sweep"
    cmd = command(sweep, tmp_path / "store")
    steps, stale = [], 0
    for _ in range(3):
        _kill_after_checkpoint(_train(cmd), sweep, time.time(), rng.uniform(0.0, 1.0))
        run = _only_run(sweep)
        steps.append(load_checkpoint(run / "checkpoint.pt")["counters"]["step"])   # never half a file
        stale += (run / "run.lock").exists()
    assert steps == sorted(steps) and steps[0] < 600, steps
    assert stale >= 1
    subprocess.run(cmd, cwd=ROOT, env=ENV, check=True, capture_output=True)
    _assert_same_run(straight, _only_run(sweep))
