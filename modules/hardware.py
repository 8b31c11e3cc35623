"""``hardware(device)``: what a run computes on, recorded with its results.

The same seed can take another path on another CPU model (different vector units round matrix products
differently), so every ``summary.json`` and every study report names the machine: CPU model, the vector and matrix
flags that change torch's kernels, the GPU (if the run used one), torch's version, its threads and BLAS, and whether MKL's AVX-512 path was forced (:mod:`modules.mkl_path`).
"""
from __future__ import annotations

import pathlib
import platform

import torch

from .mkl_path import active as mkl_avx512_shim

#: the CPU flags that select torch's (MKL's, oneDNN's) kernels
FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16")


def cpu() -> tuple[str, list[str]]:
    """(CPU model name with its family/model numbers, which of :data:`FLAGS` it has), from ``/proc/cpuinfo``
    (the platform's name elsewhere). A virtual machine may show a generic name; the numbers still tell the
    generation (e.g. AMD family 25 model 1: Zen 3; Intel family 6 model 207: Emerald Rapids)."""
    fields: dict[str, str] = {}
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
            if not line.strip():
                break                                            # the first processor is enough
    except OSError:
        pass
    name = fields.get("model name") or platform.processor() or "unknown CPU"
    if "cpu family" in fields and "model" in fields:
        name += f", family {fields['cpu family']} model {fields['model']}"
    have = set(fields.get("flags", "").split())
    return name, [f for f in FLAGS if f in have]


def kind(info: dict) -> str:
    """One line naming the hardware of :func:`hardware`'s ``info`` (what a report groups runs by)."""
    line = f"{info.get('cpu', 'unknown CPU')} ({', '.join(info.get('cpu_flags', [])) or 'no AVX2'})"
    return f"{info['gpu']} on {line}" if info.get("gpu") else line


def hardware(device: torch.device | str = "cpu") -> dict:
    """CPU model and flags, GPU name (on a CUDA ``device``), torch version, threads and BLAS: JSON-ready."""
    name, flags = cpu()
    out = {"cpu": name, "cpu_flags": flags, "torch": torch.__version__, "num_threads": torch.get_num_threads(),
           "mkl": torch.backends.mkl.is_available(), "cpu_capability": torch.backends.cpu.get_cpu_capability(),
           "mkl_avx512_shim": mkl_avx512_shim()}
    if torch.device(device).type == "cuda" and torch.cuda.is_available():
        out["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return out
