"""``autocast(device, precision)``: the mixed-precision region of TD-MPC2's update and planner.

``precision="bf16"`` runs the matrix products (linear layers, the Q ensemble's batched products) in bfloat16
under :func:`torch.autocast`, with fp32 master weights and optimiser state (autocast casts a copy per op). The
numerically delicate parts stay fp32 whatever the region: the two-hot softmax / cross-entropy
(:class:`modules.TwoHot`), SimNorm (:class:`modules.SimNorm`) and the loss reductions (autocast runs MSE in
fp32). ``"fp32"`` is a no-op. bf16 pays on CPUs with bf16 matrix units (AVX-512-BF16 / AMX) and on GPUs; without
them torch emulates it and it is far slower (``benchmarks/precision_speed.py``). ``"auto"`` (:func:`resolve_precision`)
picks bf16 on a CUDA device or a CPU with those units and fp32 elsewhere, and says why; the default stays fp32
until a bf16 learning-curve check has been run on such hardware (``conf/study/precision.yaml``).
"""
from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("fp32", "bf16", "auto")


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


def cpu_has_bf16_units() -> tuple[bool, str]:
    """(whether this CPU has bf16 matrix units, the flags that say so), read from torch's own CPU probe."""
    probes = {"avx512_bf16": "_is_avx512_bf16_supported", "amx": "_is_amx_tile_supported"}
    found = [flag for flag, fn in probes.items() if getattr(torch.cpu, fn, lambda: False)()]
    return bool(found), ", ".join(found) or "no avx512_bf16, no amx"


def resolve_precision(precision: str, device: torch.device | str) -> tuple[str, str]:
    """(``"fp32"`` or ``"bf16"``, why): ``"auto"`` becomes bf16 on CUDA or on a CPU with bf16 matrix units
    (:func:`cpu_has_bf16_units`), fp32 elsewhere; ``"fp32"``/``"bf16"`` stay as asked."""
    if check_precision(precision) != "auto":
        return precision, "as configured"
    if torch.device(device).type == "cuda":
        return "bf16", "auto: CUDA device"
    has_units, flags = cpu_has_bf16_units()
    return ("bf16" if has_units else "fp32"), f"auto: CPU {'with' if has_units else 'without'} bf16 units ({flags})"


def autocast(device: torch.device | str, precision: str = "fp32"):
    """A context manager: bf16 autocast on ``device``'s type for ``precision="bf16"``, else nothing (resolve
    ``"auto"`` with :func:`resolve_precision` first)."""
    if check_precision(precision) == "auto":
        raise ValueError("autocast needs a resolved precision (fp32 | bf16): call resolve_precision first")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)
