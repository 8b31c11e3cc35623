"""MKL's AVX-512 matrix kernels on AMD CPUs that have AVX-512 (the fastest exact fp32 path such a CPU has).

torch's CPU wheel links oneMKL, which picks its kernels by CPU vendor: on an AMD CPU it runs its AVX2 code even
where the CPU has AVX-512 (Zen 4, Zen 5). MKL asks one exported function, ``mkl_serv_intel_cpu_true``, whether the
CPU is Intel's; a one-line shared library that answers yes, put in ``LD_PRELOAD`` before the process starts, makes
MKL dispatch on the CPU's feature bits instead, so it runs the AVX-512 kernels the CPU has. The results are fp32
matrix products computed with another blocking: they differ from the default path by rounding only, as they do
between two CPU models (tests/test_mkl_path.py bounds one update's losses).

:func:`ensure` is called first thing by the training entry point: where the path applies (an AMD CPU with
``avx512f``, Linux, a C compiler to build the shim once into the user's cache, ``MICEBENCH_MKL_AVX512`` not ``0``) it
re-executes the same command line once with the shim preloaded; child processes (Hydra's joblib workers, submitit
jobs) inherit it. :func:`active` says whether this process runs with it; ``summary.json`` records it under
``hardware.mkl_avx512_shim``. ``MICEBENCH_MKL_AVX512=0`` turns it off.
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

#: the environment variable that turns the path off (``0``)
SWITCH = "MICEBENCH_MKL_AVX512"
#: set in the re-executed process, so that a failed preload cannot re-execute forever
_TRIED = "MICEBENCH_MKL_AVX512_TRIED"
SHIM_NAME = "libmicebench_mkl_avx512.so"
SHIM_SOURCE = "int mkl_serv_intel_cpu_true(void) { return 1; }\n"


def applies(cpuinfo: str | None = None) -> bool:
    """Whether the CPU is an AMD one with AVX-512 (Linux ``/proc/cpuinfo``): the only case MKL under-serves."""
    if cpuinfo is None:
        try:
            cpuinfo = pathlib.Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    first = cpuinfo.split("\n\n", 1)[0]
    fields = dict((k.strip(), v.strip()) for k, _, v in (line.partition(":") for line in first.splitlines()))
    return fields.get("vendor_id") == "AuthenticAMD" and "avx512f" in fields.get("flags", "").split()


def shim_path() -> pathlib.Path:
    """Where the shim is built: ``$XDG_CACHE_HOME/micebench`` (``~/.cache/micebench``)."""
    cache = pathlib.Path(os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache")
    return cache / "micebench" / SHIM_NAME


def build_shim() -> pathlib.Path | None:
    """The shim, compiled once with the system's C compiler (``cc``/``gcc``/``clang``); None where none works."""
    out = shim_path()
    if out.exists():
        return out
    compiler = next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
    if compiler is None:
        return None
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        src, lib = pathlib.Path(tmp) / "shim.c", pathlib.Path(tmp) / SHIM_NAME
        src.write_text(SHIM_SOURCE)
        done = subprocess.run([compiler, "-shared", "-fPIC", "-O2", "-o", str(lib), str(src)], capture_output=True)
        if done.returncode != 0:
            return None
        os.replace(lib, out)                                         # atomic: a concurrent build sees all or none
    return out


def active() -> bool:
    """Whether this process runs with the shim loaded (read from its memory map)."""
    try:
        return SHIM_NAME in pathlib.Path("/proc/self/maps").read_text()
    except OSError:
        return False


def ensure() -> None:
    """Re-execute this command line once with the shim preloaded, where it applies and is not on or switched off.
    Call it before any work (torch may be imported: the new process loads it again)."""
    if os.environ.get(SWITCH) == "0" or os.environ.get(_TRIED) or active() or not applies():
        return
    shim = build_shim()
    if shim is None:
        print(f"note: no C compiler to build {SHIM_NAME}: MKL runs its AVX2 kernels on this AMD CPU "
              f"(about 1.5x slower fp32 matrix products than its AVX-512 ones)", file=sys.stderr, flush=True)
        return
    env = dict(os.environ, **{_TRIED: "1"})
    env["LD_PRELOAD"] = ":".join(p for p in (str(shim), env.get("LD_PRELOAD", "")) if p)
    sys.stdout.flush(), sys.stderr.flush()
    os.execve(sys.executable, list(sys.orig_argv), env)
