"""Where torch runs a learned detector: `--device auto|cpu|cuda`.

The CPU is the default and the only device the suite needs. Weights are saved from the
CPU (safetensors), so an artifact trained on one device loads on any other; a window
scored on another device gives the CPU's probability to within float32 rounding.
"""

from __future__ import annotations

from typing import Literal

import torch

from handover_core.errors import ConfigError

DeviceName = Literal["auto", "cpu", "cuda"]
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")


def resolve_device(name: str) -> torch.device:
    """`cpu`, `cuda` (an error without a CUDA device) or `auto` (CUDA where there is one)."""
    if name not in DEVICES:
        raise ConfigError(f"--device: expected one of {', '.join(DEVICES)}, got {name!r}")
    if name == "cpu":
        return torch.device("cpu")
    if torch.cuda.is_available():
        return torch.device("cuda")
    if name == "cuda":
        build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        raise ConfigError(
            f"--device cuda: no CUDA device is available (torch {torch.__version__}, {build})"
        )
    return torch.device("cpu")


def describe_device(device: torch.device) -> str:
    """`cpu`, or `cuda:0 (<card name>)`: what an artifact records it was trained on."""
    if device.type != "cuda":
        return device.type
    index = device.index if device.index is not None else torch.cuda.current_device()
    return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
