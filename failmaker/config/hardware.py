"""Where the work runs: `--device cpu|cuda|auto`, `--precision fp32|bf16|auto`, and Ray (start_ray).

bf16 is mixed precision (torch.autocast): float32 master weights, optimizer state, losses and
TD targets; bfloat16 only inside the matmuls, where the CPU's AMX / AVX-512-bf16 units (or a
GPU's tensor cores) make them several times faster. Rollouts stay float64 NumPy.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from pathlib import Path

from failmaker.config.knobs import knob
from failmaker.errors import ConfigError

DEVICES = ("cpu", "cuda", "auto")
PRECISIONS = ("fp32", "bf16", "auto")


@dataclass
class Hardware:
    """Where the networks run; both are saved resolved in config.json."""

    device: str = knob(
        "auto",
        help="Where the networks run: cpu, cuda or auto (a GPU when torch sees one); saved resolved in config.json.",
    )
    precision: str = knob(
        "auto",
        help="fp32, bf16 (mixed: bf16 matmuls, float32 weights, optimizer and TD "
        "targets) or auto (bf16 where the CPU has AMX / AVX-512-bf16 units or the GPU supports "
        "bf16, and the networks are >= 128 wide; else fp32); saved resolved in config.json.",
    )


def cpu_bf16_features() -> list[str]:
    """The CPU's bf16 matrix features torch can use (empty: bf16 runs emulated, slower than fp32)."""
    import torch

    found = []
    checks = (("amx_bf16", "_is_amx_tile_supported"), ("avx512_bf16", "_is_avx512_bf16_supported"))
    for flag, fn in checks:
        probe = getattr(torch.cpu, fn, None)
        if probe is not None:
            if probe():
                found.append(flag)
        elif flag in _cpuinfo_flags():  # older torch without the probe
            found.append(flag)
    return found


def _cpuinfo_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def resolve_device(name: str) -> str:
    """'auto': cuda when a GPU is visible, else cpu. 'cuda' without a GPU is an error, not a fallback."""
    if name not in DEVICES:
        raise ConfigError(f"device must be one of {', '.join(DEVICES)}, got {name!r}")
    if name == "cpu":
        return name
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            f"device 'cuda' asked for, but torch sees no CUDA GPU (torch {torch.__version__}); use --device cpu or auto"
        )
    return name


AUTO_MIN_WIDTH = 128  # narrower networks stay fp32 under auto: 2 x 64 gains <= 1.2x (docs/benchmarks.md)


def resolve_precision(name: str, device: str, hidden: tuple[int, ...] | None = None) -> str:
    """'auto': bf16 where the hardware has bf16 matmul units (AMX / AVX-512-bf16 CPU, bf16 GPU)
    and the networks are wide enough for them to pay (`hidden` at least AUTO_MIN_WIDTH), else fp32."""
    if name not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(PRECISIONS)}, got {name!r}")
    if name != "auto":
        return name
    if hidden is not None and max(hidden, default=0) < AUTO_MIN_WIDTH:
        return "fp32"
    import torch

    if device == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if cpu_bf16_features() else "fp32"


class SlowPrecisionWarning(UserWarning):
    """bf16 asked for on a CPU without bf16 matmul units: torch emulates it, many times slower than fp32."""


def warn_if_emulated(device: str, precision: str) -> None:
    """Warn when bf16 would run emulated (an explicit --precision bf16, or a bf16 run resumed, on such
    a CPU): not wrong, but on a 2-core AMD EPYC the driving update took 25-40x as long as in fp32 (2026-12-21)."""
    if precision == "bf16" and device == "cpu" and not cpu_bf16_features():
        warnings.warn(
            "precision bf16 on a CPU without bf16 matmul units (lscpu flags amx_bf16, avx512_bf16): "
            "torch emulates it, many times slower than fp32 (benchmarks/bench_core.py --skip-train "
            "measures it here); --precision fp32 or auto runs fast on this machine, as a run of its own",
            SlowPrecisionWarning,
            stacklevel=3,
        )


def autocast(device: str, precision: str):
    """The context the networks' forward passes run in."""
    import torch

    if precision == "bf16":
        return torch.autocast(device_type=device, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def describe() -> str:
    """One line for benchmark headers: what auto resolves to here and why."""
    import torch

    dev = resolve_device("auto")
    feats = cpu_bf16_features()
    gpu = torch.cuda.get_device_name(0) if dev == "cuda" else "no GPU"
    return (
        f"torch {torch.__version__}, {gpu}, CPU bf16 units: {', '.join(feats) or 'none'}; "
        f"auto -> {dev}, {resolve_precision('auto', dev)} for networks >= {AUTO_MIN_WIDTH} wide, fp32 below"
    )


def start_ray(ray, address: str, num_cpus: int | None = None, runtime_env: dict | None = None) -> bool:
    """Start Ray here (address "local", with `num_cpus` CPUs or all) or join the cluster at `address`,
    unless this process already has Ray. True when this call started it: the caller shuts it down."""
    if ray.is_initialized():
        return False
    opts = {"include_dashboard": False, "log_to_driver": False}
    if runtime_env is not None:
        opts["runtime_env"] = runtime_env
    if address == "local":
        ray.init(num_cpus=num_cpus, **opts)
    else:
        ray.init(address=address, **opts)
    return True
