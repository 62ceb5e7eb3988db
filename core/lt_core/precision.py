"""Which float precision to run the networks in: one function decides, for every caller.

``precision`` settings everywhere (the pipeline config, the node, the benchmarks, the demo) take
``"auto"`` (the default), ``"fp32"`` or ``"bf16"``. ``bf16`` means bf16 autocast: about half the
model time where the hardware computes bf16 natively (CUDA GPUs of compute capability 8+, CPUs
with AVX512-BF16 or AMX, ARM CPUs with BF16), and *much slower* than fp32 where it is emulated
(measured on an AVX2-only AMD EPYC: a ConvTranspose2d forward took minutes in bf16, 6.35 s in
fp32 for the paper volumetric preset). ``auto`` therefore picks bf16 only where it is native.
"""

from __future__ import annotations

import functools
from pathlib import Path

import torch

PRECISIONS = ("auto", "fp32", "bf16")

# /proc/cpuinfo flags of native bf16 arithmetic: x86 AVX512-BF16 and AMX-BF16, ARMv8.6 BF16.
_CPU_BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})


@functools.lru_cache(maxsize=1)
def cpu_has_bf16() -> bool:
    """True when this CPU computes bf16 natively (Linux ``/proc/cpuinfo`` flags; False elsewhere)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip().lower() in ("flags", "features"):
            return bool(_CPU_BF16_FLAGS & set(value.split()))
    return False


def device_has_bf16(device: str | torch.device) -> bool:
    """True when ``device`` computes bf16 natively."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        return cpu_has_bf16()
    return False


def resolve_precision(
    precision: str, device: str | torch.device = "cpu", *, bf16_accurate: bool = True
) -> str:
    """The precision to run: ``"fp32"`` or ``"bf16"`` (``"auto"`` -> bf16 where it is native and
    the model is ``bf16_accurate``: some are not, e.g. BlazePose's landmarks move by up to 7 % of
    the crop in bf16).

    Raises:
        ValueError: ``precision`` is not one of :data:`PRECISIONS`.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_accurate and device_has_bf16(device) else "fp32"
    return precision


def precision_warning(precision: str, device: str | torch.device = "cpu") -> str | None:
    """A warning for a user who forced bf16 where it is emulated, else None."""
    if precision == "bf16" and not device_has_bf16(device):
        return (
            f"precision bf16 on {torch.device(device)}, which has no native bf16 arithmetic: it is "
            "emulated there and can be many times slower than fp32 (precision 'auto' picks fp32 here)"
        )
    return None


def autocast(precision: str, device: str | torch.device):
    """The autocast context of a *resolved* precision (``"fp32"``: a disabled autocast)."""
    device = torch.device(device)
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")
