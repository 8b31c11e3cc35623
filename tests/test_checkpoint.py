"""Checkpoints never run code: plain content only, weights_only loading, clear errors naming the file."""
import os
import pathlib
import subprocess
import sys

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

torch.set_num_threads(1)
ROOT = pathlib.Path(__file__).resolve().parents[1]


class _Payload:
    """Runs a command when unpickled (what a crafted checkpoint would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _crafted(path, marker):
    torch.save({"config": {"env": {}}, "agent": _Payload(marker)}, path)


def test_round_trip_of_plain_state(tmp_path):
    state = {"counters": {"step": 3, "wall_s": 1.5, "pretrained": True}, "w": torch.randn(3),
             "opt": {"state": {0: {"exp_avg": torch.zeros(2)}}, "param_groups": [{"lr": 1e-3, "params": [0]}]},
             "rng": torch.get_rng_state(), "none": None, "shape": torch.Size([2, 3]), "dtype": torch.float32}
    save_checkpoint(tmp_path / "c.pt", state)
    back = load_checkpoint(tmp_path / "c.pt")
    assert back["counters"] == state["counters"] and torch.equal(back["w"], state["w"])
    assert back["opt"]["state"][0]["exp_avg"].shape == (2,) and back["dtype"] == torch.float32
    assert not list(tmp_path.glob("*.tmp"))


def test_saving_non_plain_content_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"\['agent'\]\['x'\].*_Payload"):
        save_checkpoint(tmp_path / "c.pt", {"agent": {"x": _Payload("m")}})
    assert not (tmp_path / "c.pt").exists()


def test_crafted_checkpoint_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    _crafted(tmp_path / "checkpoint.pt", marker)
    with pytest.raises(CheckpointError, match="checkpoint.pt: refused"):
        load_checkpoint(tmp_path / "checkpoint.pt")
    from training.policy_kl import kl_table
    from training.evaluate import load_agent

    with pytest.raises(CheckpointError, match="refused"):
        load_agent(tmp_path)
    with pytest.raises(CheckpointError, match="refused"):
        kl_table(str(tmp_path), [])
    assert not marker.exists()


def test_crafted_checkpoint_under_evaluate_cli_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    _crafted(tmp_path / "checkpoint.pt", marker)
    res = subprocess.run([sys.executable, "-m", "training.evaluate", f"run_dir={tmp_path}", "gif=false",
                          "progress=false", f"hydra.run.dir={tmp_path / 'out'}"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode != 0 and "refused" in res.stderr and not marker.exists()


def test_evaluate_with_a_mistyped_run_dir_creates_nothing(tmp_path):
    typo = tmp_path / "no_such_run"
    res = subprocess.run([sys.executable, "-m", "training.evaluate", f"run_dir={typo}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode != 0 and "no checkpoint.pt" in res.stderr and not typo.exists()


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty"])
def test_corrupt_checkpoint_names_the_file(tmp_path, damage):
    path = save_checkpoint(tmp_path / "checkpoint.pt", {"w": torch.randn(100)})
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "garbage": b"\x80\x04garbage" * 10, "empty": b""}[damage])
    with pytest.raises(CheckpointError, match=r"checkpoint\.pt: not a readable checkpoint.*corrupt or truncated"):
        load_checkpoint(path)


def test_a_checkpoint_that_is_not_a_dict_or_missing_is_a_clear_error(tmp_path):
    torch.save([1, 2], tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="must hold a dict"):
        load_checkpoint(tmp_path / "c.pt")
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        load_checkpoint(tmp_path / "nope.pt")


_plain = st.recursive(
    st.none() | st.booleans() | st.integers(-2**62, 2**62) | st.floats(allow_nan=False) | st.text(max_size=8)
    | st.builds(torch.zeros, st.integers(0, 4)),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=6), kids, max_size=4),
    max_leaves=12)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(state=st.dictionaries(st.text(max_size=6), _plain, max_size=4))
def test_fuzz_plain_states_round_trip(tmp_path, state):
    back = load_checkpoint(save_checkpoint(tmp_path / "f.pt", state))
    assert list(back) == list(state)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut=st.integers(0, 10_000), flip=st.integers(0, 10_000))
def test_fuzz_damaged_checkpoints_fail_cleanly(tmp_path, cut, flip):
    path = save_checkpoint(tmp_path / "f.pt", {"w": torch.arange(64.0), "c": {"step": 1}})
    data = bytearray(path.read_bytes())
    data[flip % len(data)] ^= 0xFF
    path.write_bytes(bytes(data[: max(cut % (len(data) + 1), 0)]))
    try:
        assert isinstance(load_checkpoint(path), dict)  # a flip inside tensor data still reads
    except CheckpointError as e:
        assert "f.pt" in str(e)
