"""``autocast(device, precision)``: the mixed-precision region of TD-MPC2's update and planner.

``precision="bf16"`` runs the matrix products (linear layers, the Q ensemble's batched products) in bfloat16
under :func:`torch.autocast`, with fp32 master weights and optimiser state (autocast casts a copy per op). The
numerically delicate parts stay fp32 whatever the region: the two-hot softmax / cross-entropy
(:class:`modules.TwoHot`), SimNorm (:class:`modules.SimNorm`) and the loss reductions (autocast runs MSE in
fp32). ``"fp32"`` is a no-op. bf16 pays on CPUs with bf16 matrix units (AVX-512-BF16 / AMX) and on GPUs; on an
AVX2-only CPU torch emulates it and it is far slower (``benchmarks/precision_speed.py``), so the default is fp32.
"""
from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("fp32", "bf16")


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


def autocast(device: torch.device | str, precision: str = "fp32"):
    """A context manager: bf16 autocast on ``device``'s type for ``precision="bf16"``, else nothing."""
    if check_precision(precision) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)
