"""What decides the last bits of this machine's float results, and a one-line description of the machine."""

import os
import platform

import mujoco
import numpy as np
import torch


def cpu_info(field: str) -> str:
    """One field of /proc/cpuinfo's first processor ('vendor_id', 'model name'); 'unknown' where there is none."""
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.split(":")[0].strip() == field), "unknown")
    except OSError:
        return "unknown"


def numerics_signature() -> str:
    """What decides the last bits of this machine's float results: the CPU vendor, numpy's AVX512 kernels (its SIMD
    extensions found at run time), torch's CPU capability, and the versions of numpy, torch and MuJoCo
    ('AuthenticAMD numpy:- torch:AVX2 | numpy 2.4.6, torch 2.13.0+cpu, mujoco 4.0.0'). numpy and torch pick their SIMD
    kernels at run time and a release may change a kernel, so the same code and seed give other last bits on another
    kind of CPU or another release: an exact resume, or a bit-identical comparison with recorded numbers, holds
    between machines of one signature (tests/numerics.py, analysis/long_runs.py)."""
    simd = np.show_config(mode="dicts")["SIMD Extensions"]
    found = simd.get("baseline", []) + simd.get("found", [])
    avx512 = ",".join(sorted(k for k in found if k.startswith("AVX512") or k == "X86_V4")) or "-"
    hardware = f"{cpu_info('vendor_id')} numpy:{avx512} torch:{torch.backends.cpu.get_cpu_capability()}"
    return f"{hardware} | numpy {np.__version__}, torch {torch.__version__}, mujoco {mujoco.__version__}"


def machine_description() -> str:
    return (
        f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, torch {torch.__version__}, "
        f"mujoco {mujoco.__version__}".replace("  ", " ")
    )
