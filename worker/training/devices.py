"""The torch device a training config names, checked before any work starts."""

from __future__ import annotations

import torch


class DeviceUnavailable(RuntimeError):
    """The config names a device this process cannot use."""


def torch_device(name: str) -> torch.device:
    """``torch.device(name)`` for "cpu", "cuda" or "cuda:N"; a CUDA device this process cannot use
    raises :class:`DeviceUnavailable` with one line naming it, instead of an error from inside the
    first kernel after the environments were built."""
    device = torch.device(name)
    if device.type != "cuda":
        return device
    if not torch.cuda.is_available():
        built = f"built for CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        raise DeviceUnavailable(
            f"device {name!r} asked for, but this worker sees no CUDA device (torch {torch.__version__}, {built}); "
            "send CUDA jobs to a worker on a GPU machine (dexprefs worker --queues gpu)"
        )
    count = torch.cuda.device_count()
    if device.index is not None and device.index >= count:
        raise DeviceUnavailable(f"device {name!r} asked for, but this worker has {count} CUDA device(s)")
    return device
