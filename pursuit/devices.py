"""The one `device` setting: a torch device this machine has, or one line that says why not."""

from __future__ import annotations

import torch

from pursuit.errors import PursuitError


class DeviceError(PursuitError):
    """A device setting that names no device, or one this machine does not have."""


def resolve_device(name: str, key: str = "device") -> torch.device:
    """``torch.device(name)`` when this machine has it; else one `DeviceError` line naming the fix."""
    try:
        device = torch.device(str(name))
    except (RuntimeError, ValueError):
        raise DeviceError(f"{key}={name} is not a torch device; use {key}=cpu, {key}=cuda or "
                          f"{key}=cuda:N") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise DeviceError(f"{key}={name}: torch sees no CUDA device on this machine (this torch is "
                              f"{torch.__version__}); use {key}=cpu")
        if device.index is not None and device.index >= count:
            raise DeviceError(f"{key}={name}: this machine has {count} CUDA device(s), cuda:0 to "
                              f"cuda:{count - 1}; pick one of them")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise DeviceError(f"{key}={name}: torch sees no MPS device on this machine; use {key}=cpu")
    elif device.type not in ("cpu", "cuda", "mps"):
        raise DeviceError(f"{key}={name}: pursuit runs on cpu, cuda or mps; use one of them")
    return device


def native_bf16(device: torch.device) -> tuple[bool, str]:
    """Whether ``device`` runs bfloat16 matrix products in hardware, and what was found. A CPU
    without AVX512-BF16 or AMX emulates them (on the project's AVX2 CPU a bf16 product of the
    update's shapes took 15x its float32 time: benchmarks/update_limit.py)."""
    if device.type == "cuda":
        ok = torch.cuda.is_bf16_supported()
        return ok, f"{torch.cuda.get_device_name(device)} {'supports' if ok else 'does not support'} bf16"
    if device.type == "cpu":
        avx512_bf16, amx = torch.cpu._is_avx512_bf16_supported(), torch.cpu._is_amx_tile_supported()
        found = ", ".join(n for n, on in (("AVX512-BF16", avx512_bf16), ("AMX", amx)) if on)
        return avx512_bf16 or amx, (f"this CPU has {found}" if found else
                                    f"this CPU has neither AVX512-BF16 nor AMX (torch sees "
                                    f"{torch.backends.cpu.get_cpu_capability()})")
    return False, f"bf16 autocast is not used on {device.type}"
