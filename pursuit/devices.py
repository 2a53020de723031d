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
    without AVX512-BF16 or AMX-BF16 emulates them (on the project's AVX2 CPU a bf16 product of the
    update's shapes took 15x its float32 time: benchmarks/update_limit.py).

    CUDA: compute capability 8.0 or above (Ampere on), of ``device`` itself. Not
    ``torch.cuda.is_bf16_supported()``: by default it also says True where bf16 is only emulated
    (a bf16 tensor can be made on any card: a V100 or T4 would pass), and it reads the current
    device rather than the one named. ROCm: as torch's own check, every card it supports.
    CPU: the ``avx512_bf16`` or ``amx_bf16`` flag (``amx_tile`` alone names the tile registers,
    not the bf16 products). An ARM core's BF16 extension is not counted: no bf16 update has been
    timed on one."""
    if device.type == "cuda":
        name = torch.cuda.get_device_name(device)
        if torch.version.hip:
            return True, f"{name} (ROCm) supports bf16"
        major, minor = torch.cuda.get_device_capability(device)
        ok = major >= 8
        return ok, (f"{name} (compute capability {major}.{minor}) "
                    f"{'has' if ok else 'has no'} bf16 tensor cores")
    if device.type == "cpu":
        flags = torch.cpu.get_capabilities()
        found = [name for key, name in BF16_CPU_FLAGS.items() if flags.get(key, False)]
        return bool(found), (f"this CPU has {', '.join(found)}" if found else
                             f"this CPU has neither AVX512-BF16 nor AMX-BF16 (torch sees "
                             f"{torch.backends.cpu.get_cpu_capability()})")
    return False, f"bf16 autocast is not used on {device.type}"


BF16_CPU_FLAGS = {"avx512_bf16": "AVX512-BF16", "amx_bf16": "AMX-BF16"}  # torch.cpu.get_capabilities keys


def resolve_update_dtype(requested: str, device: torch.device,
                         stored: str | None = None) -> tuple[str, str | None]:
    """``train.update_dtype`` as the run uses it (``float32`` or ``bfloat16``), and the line for its
    log where the choice needs saying (what ``auto`` chose, a fallback, a change from the
    checkpoint's dtype), else None.

    ``auto``: bfloat16 where `native_bf16` says the device has it, float32 elsewhere. On a resume
    (``stored``: the dtype the checkpoint's config records), ``auto`` keeps the checkpoint's
    dtype, so the run keeps its rounding unless a value is named on purpose (the checkpoint's
    bfloat16 only where this device has it). ``bfloat16`` on a device without it: float32, because
    an emulated bf16 product is slower than float32's."""
    ok, found = native_bf16(device) if requested != "float32" else (False, "")
    if requested == "auto" and stored in UPDATE_DTYPES_RUN:
        resolved = stored if ok or stored == "float32" else "float32"
        why = "this run keeps it" if resolved == stored else f"but {found}; the update runs in float32"
        return resolved, f"train.update_dtype=auto: the checkpoint's update ran in {stored}; {why}"
    if requested == "auto":
        resolved = "bfloat16" if ok else "float32"
        return resolved, f"train.update_dtype=auto: {found}; the update runs in {resolved}"
    if requested == "bfloat16" and not ok:
        return "float32", f"train.update_dtype=bfloat16: {found}; the update runs in float32"
    if stored in UPDATE_DTYPES_RUN and stored != requested:
        return requested, (f"train.update_dtype={requested}: the checkpoint's update ran in {stored}; "
                           f"this run's runs in {requested}")
    return requested, None


UPDATE_DTYPES_RUN = ("float32", "bfloat16")  # what a run records: auto resolved to one of them


def autocast(device: torch.device, bf16: bool) -> torch.autocast:
    """The update's autocast: bfloat16 on ``device``'s own type (``cpu`` or ``cuda``), so the same
    code runs the bf16 update on a CPU with the instructions and on a GPU; a no-op when not
    ``bf16``."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16)
