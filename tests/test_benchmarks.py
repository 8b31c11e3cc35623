"""Benchmark scripts run end to end (smoke only: no timing assertions).

The script runs in a subprocess: it imports ``torchrl.trainers.algorithms.configs``, which registers Hydra
schemas (e.g. ``logger/csv``) in the process-wide ConfigStore that would clash with ``conf/logger/csv.yaml``.
"""
import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_tdmpc2_speed_smoke(tmp_path):
    out = tmp_path / "speed.json"
    args = ["--presets", "tiny", "--batch", "4", "--repeats", "1", "--warmup", "1", "--min-time", "0",
            "--samples", "16", "--iterations", "1", "--elites", "2", "--pi-trajs", "2", "--envs", "1", "2",
            "--vp-presets", "tiny", "--json", str(out)]
    proc = subprocess.run([sys.executable, "benchmarks/tdmpc2_speed.py", *args], cwd=ROOT, check=True,
                          capture_output=True, text=True)
    rows = json.loads(out.read_text())["rows"]
    for section in ("updates/s", "plans/s"):
        impls = {r["impl"] for r in rows if r["section"] == section}
        assert {"ours", "torchrl"} <= impls, (section, impls)
    assert all(r["rate"] is not None and r["rate"] > 0 for r in rows), [r for r in rows if not r["rate"]]
    assert {r["setting"].split()[0] for r in rows if r["section"] == "plans/s"} == {"N=1", "N=2"}
    assert len([r for r in rows if r["section"] == "VP cost"]) == 4  # td, grid 20, grid 5, sample 25
    assert "| updates/s | tiny |" in proc.stdout and "| torchrl |" in proc.stdout and "threads=1" in proc.stdout


def test_tdmpc2_speed_vp_only_with_before_smoke(tmp_path):
    out = tmp_path / "vp.json"
    args = ["--presets", "tiny", "--batch", "4", "--repeats", "1", "--warmup", "1", "--min-time", "0",
            "--vp-presets", "tiny", "--vp-only", "--vp-before", "--clock", "process", "--skip-torchrl",
            "--json", str(out)]
    subprocess.run([sys.executable, "benchmarks/tdmpc2_speed.py", *args], cwd=ROOT, check=True,
                   capture_output=True, text=True)
    rows = json.loads(out.read_text())["rows"]
    assert {r["section"] for r in rows} == {"VP cost"} and len(rows) == 5  # + the "before" implementation
    before = next(r for r in rows if r["impl"].endswith("before"))
    assert before["rate"] > 0 and before["note"].startswith("max abs diff new vs before")
    assert float(before["note"].split()[6]) < 1e-5  # the two penalties agree

def test_baselines_speed_smoke():
    proc = subprocess.run([sys.executable, "benchmarks/baselines_speed.py", "--agents", "dqn", "iql", "--rounds", "1",
                           "--seconds", "0.05"], cwd=ROOT, check=True, capture_output=True, text=True)
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| dqn") or line.startswith("| iql")]
    assert len(rows) == 2 and all(" % |" in r for r in rows)


def test_env_throughput_smoke():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # the children import this checkout's cellworld
    proc = subprocess.run([sys.executable, "benchmarks/env_throughput.py", "--sizes", "2", "--threads", "1",
                           "--seconds", "0.2"], cwd=ROOT, check=True, capture_output=True, text=True, env=env)
    assert "| 2 | 1 | C kernel |" in proc.stdout and "| 2 | 1 | torch eager |" in proc.stdout
    assert "CPU pressure" in proc.stdout


def test_world_tables_smoke():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # the script imports this checkout's cellworld
    proc = subprocess.run([sys.executable, "benchmarks/world_tables.py", "--worlds", "00_00", "oasis_14_02"], cwd=ROOT,
                          env=env, check=True, capture_output=True, text=True)
    assert "| 00_00 | computed_coordinates_rule | 0 |" in proc.stdout
    assert "| oasis_14_02 | computed_lab_current_rule |" in proc.stdout
    assert "cold [s] | cached [s] | second [s]" in proc.stdout and "slowest cached load" in proc.stdout


@pytest.mark.slow
def test_precision_speed_smoke():   # bf16 products are emulated (slow) on CPUs without bf16 units: 20-30 s there
    proc = subprocess.run([sys.executable, "benchmarks/precision_speed.py", "--repeats", "1", "--model", "tiny"],
                          cwd=ROOT, check=True, capture_output=True, text=True, timeout=600)
    assert "| update (tiny model" in proc.stdout and "bf16 speed-up" in proc.stdout


@pytest.mark.slow
def test_main_job_speed_smoke():
    proc = subprocess.run([sys.executable, "benchmarks/main_job_speed.py", "--base", "HEAD", "--rounds", "1",
                           "--steps", "240", "--skip", "0", "--", "debug=tiny", "seed_steps=40", "pretrain_updates=5",
                           "log_every=40"], cwd=ROOT, check=True, capture_output=True, text=True, timeout=900)
    assert "ratio this / base" in proc.stdout


def test_run_cpu_seconds_smoke(tmp_path):
    proc = subprocess.run([sys.executable, "benchmarks/run_cpu_seconds.py", "--base", "HEAD", "--keep", str(tmp_path),
                           "--", "experiment=tdmpc2", "debug=tiny"], cwd=ROOT, check=True, capture_output=True,
                          text=True, timeout=900)
    assert "ratio this / base" in proc.stdout and "flags:" in proc.stdout.splitlines()[0]
    assert (tmp_path / "this0" / "summary.json").exists() and (tmp_path / "base0" / "summary.json").exists()


@pytest.mark.slow
def test_gym_speed_smoke():   # five interpreters, one per side: 25-40 s
    proc = subprocess.run([sys.executable, "benchmarks/gym_speed.py", "--rounds", "1", "--seconds", "0.1",
                           "--baseline", str(ROOT)], cwd=ROOT, check=True, capture_output=True, text=True)
    for side in ("| gym fast |", "| gym via TorchRL (fast=False) |", "| baseline: `gymnasium.make` default |"):
        assert side in proc.stdout
    assert "load before" in proc.stdout


def test_time_to_result_needs_the_streak(tmp_path):
    """The target counts only evaluations in a row: 0.96, 0.90, 0.97, 0.98 completes 2-in-a-row at the 4th."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import time_to_result as ttr
    finally:
        sys.path.pop(0)
    run = tmp_path / "seed0"
    run.mkdir()
    header = "step,success,goal_rate,puffs,return,steps_to_goal,length,eval_s,wall_s,updates\n"
    goal = [0.96, 0.90, 0.97, 0.98]
    rows = [f"{2000 * (i + 1)},0.5,{g},1.0,0.0,20.0,30.0,60.0,{120.0 * (i + 1)},{1000 * i}\n" for i, g in enumerate(goal)]
    (run / "eval.csv").write_text(header + "".join(rows))
    loaded = ttr.read_eval(run)
    assert loaded[-1]["wall_total_s"] == 480.0 + 4 * 60.0   # training wall-clock plus every evaluation so far
    assert ttr.first_hit(loaded, "goal_rate", 0.95, 2)["step"] == 8000
    assert ttr.first_hit(loaded, "goal_rate", 0.95, 1)["step"] == 2000
    assert ttr.first_hit(loaded, "goal_rate", 0.99, 2) is None
    assert "| seed0 | not reached" in ttr.summary({"seed0": loaded}, "goal_rate", 0.99, 2)
    assert "| seed0 | reached | 8,000 | 8.0 | 12.0 | 0.50 | 4 | 0.98 |" in ttr.summary({"seed0": loaded}, "goal_rate", 0.95, 2)


def test_batched_seeds_smoke():
    proc = subprocess.run([sys.executable, "benchmarks/batched_seeds.py", "--presets", "regime", "--members", "2",
                           "--repeats", "1", "--calls", "1"], cwd=ROOT, check=True, capture_output=True, text=True,
                          timeout=600)
    assert "| regime | 2 |" in proc.stdout and "bound step gain" in proc.stdout


@pytest.mark.slow
def test_compile_speed_smoke():   # compiles the loss twice (cold, then warm): 1.5-2 CPU-minutes
    proc = subprocess.run([sys.executable, "benchmarks/compile_speed.py", "--mode", "whole", "--presets", "regime",
                           "--repeats", "1"], cwd=ROOT, check=True, capture_output=True, text=True, timeout=900)
    assert "| regime (batch 512) |" in proc.stdout and "compile, warm cache" in proc.stdout


def test_vp_update_cost_smoke():   # the late batch rolls out the CPU preset's 33 straight-runner episodes
    proc = subprocess.run([sys.executable, "benchmarks/vp_update_cost.py", "--preset", "cpu", "--rounds", "1",
                           "--updates", "1", "--variants", "grid4", "--batches", "early", "late"], cwd=ROOT,
                          check=True, capture_output=True, text=True, timeout=600)
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| grid 4 x 4")]
    assert len(rows) == 2 and "| early (100%) |" in rows[0] and "| late (" in rows[1]


@pytest.mark.slow
def test_mkl_path_speed_smoke():   # four interpreters' worth of work: ~45 s
    from modules.mkl_path import build_shim

    if build_shim() is None:
        pytest.skip("no C compiler to build the shim")
    proc = subprocess.run([sys.executable, "benchmarks/mkl_path_speed.py", "--preset", "cpu", "--rounds", "1",
                           "--calls", "1"], cwd=ROOT, check=True, capture_output=True, text=True, timeout=600)
    assert "| update (ms) |" in proc.stdout and "flags:" in proc.stdout.splitlines()[0]


@pytest.mark.slow
def test_run_anatomy_smoke():   # ~25 s
    proc = subprocess.run([sys.executable, "benchmarks/run_anatomy.py", "--preset", "cpu"], cwd=ROOT, check=True,
                          capture_output=True, text=True, timeout=600)
    assert "| one update |" in proc.stdout and "| one env step (0.5 updates + 1/8 plan) |" in proc.stdout


def test_gpu_check_without_cuda_says_so_and_stops():
    """On a CPU build of torch the GPU script names what is missing and exits 2, starting no run."""
    if __import__("torch").cuda.is_available():
        pytest.skip("a CUDA device is present")
    proc = subprocess.run([sys.executable, "benchmarks/gpu_check.py", "--no-tests"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "no CUDA device" in proc.stdout and "timing" not in proc.stdout


@pytest.mark.slow   # ≈ 30 s idle, 3 min beside two training runs: a subprocess training run cut by the script
def test_gpu_check_cpu_smoke(tmp_path):
    """The GPU script's machinery on a CPU: one debug=tiny row with a rate read from the run's train.csv."""
    out = tmp_path / "gpu.json"
    proc = subprocess.run([sys.executable, "benchmarks/gpu_check.py", "--device", "cpu", "--smoke", "--only",
                           "regime / TD-MPC2", "--seconds", "240", "--out", str(out)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (row,) = json.loads(out.read_text())["rows"]
    assert row["status"] == "ran" and row["last_step"] == 400 and row["env_steps_per_s"] > 0, row
    assert row["peak_memory_mib"] > 50 and "| regime / TD-MPC2 |" in proc.stdout
