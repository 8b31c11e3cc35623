"""MKL's AVX-512 path (modules/mkl_path.py): where it applies, that the entry point re-executes once with the shim,
that the off switch holds, and that one TD-MPC2 update computes the same losses on either path up to fp32 rounding.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from modules import mkl_path

AMD = "vendor_id\t: AuthenticAMD\ncpu family\t: 26\nflags\t\t: fpu avx2 fma avx512f avx512bw\n\nvendor_id\t: x\n"


def test_applies_only_to_amd_cpus_with_avx512():
    assert mkl_path.applies(AMD)
    assert not mkl_path.applies(AMD.replace(" avx512f avx512bw", ""))                     # Zen 3: AVX2 only
    assert not mkl_path.applies(AMD.replace("AuthenticAMD", "GenuineIntel"))            # MKL serves Intel already
    assert not mkl_path.applies("")


def test_ensure_reexecutes_once_with_the_shim_preloaded(monkeypatch, tmp_path):
    shim = tmp_path / mkl_path.SHIM_NAME
    calls = []
    monkeypatch.setattr(mkl_path, "applies", lambda: True)
    monkeypatch.setattr(mkl_path, "active", lambda: False)
    monkeypatch.setattr(mkl_path, "build_shim", lambda: shim)
    monkeypatch.setattr(os, "execve", lambda exe, argv, env: calls.append((exe, argv, env)))
    for name in (mkl_path.SWITCH, mkl_path._TRIED):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("LD_PRELOAD", "/other.so")
    mkl_path.ensure()
    (exe, argv, env), = calls
    assert exe == sys.executable and argv == list(sys.orig_argv)
    assert env["LD_PRELOAD"] == f"{shim}:/other.so" and env[mkl_path._TRIED] == "1"
    monkeypatch.setenv(mkl_path._TRIED, "1")              # the re-executed process does not loop
    mkl_path.ensure()
    monkeypatch.delenv(mkl_path._TRIED)
    monkeypatch.setenv(mkl_path.SWITCH, "0")              # the off switch
    mkl_path.ensure()
    assert len(calls) == 1


UPDATE = textwrap.dedent("""
    import json, sys, torch
    sys.path.insert(0, "tests")
    from test_tdmpc2_agent import SETTINGS, build_agent
    from benchmarks.vp_update_cost import window_batch
    from modules.mkl_path import active
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model, agent_cfg, value, extra = SETTINGS["fork_vp"]
    model = {**model, "latent_dim": 128, "enc_dim": 256, "mlp_dim": 512}     # matrices MKL blocks per ISA
    agent = build_agent(model, agent_cfg, value, seed=0, **extra)
    metrics, td_error = agent.update(window_batch(256, agent.slice_len, 10, 3))
    print(json.dumps({"active": active(), "td_error_sum": float(td_error.sum()),
                      **{k: float(v) for k, v in metrics.items()}}))
""")


def test_one_update_agrees_with_the_default_path_to_rounding(tmp_path):
    """Both paths compute fp32 products exactly rounded per operation, but block the sums differently: the losses
    of one update agree to 1e-4 relative (measured on an AMD EPYC family 26 model 2: at most 1.4e-7, most equal)."""
    shim = mkl_path.build_shim()
    if shim is None:
        pytest.skip("no C compiler to build the shim")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    results = []
    for preload in ("", str(shim)):
        env = {**os.environ, "LD_PRELOAD": preload, "PYTHONPATH": root}
        done = subprocess.run([sys.executable, "-c", UPDATE], cwd=root, env=env, capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        results.append(json.loads(done.stdout.strip().splitlines()[-1]))
    default, forced = results
    assert not default.pop("active") and forced.pop("active")
    assert default.keys() == forced.keys() and default
    for key in default:
        assert forced[key] == pytest.approx(default[key], rel=1e-4, abs=1e-6), key
