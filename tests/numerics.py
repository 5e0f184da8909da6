"""What decides the last bits of this machine's float results, for the tests that compare numbers bit for bit with
numbers recorded earlier (tests/test_tasks.py, tests/test_identical_metrics.py).

numpy picks SIMD kernels for its transcendental functions at run time (AVX512 ones differ from AVX2 ones in the last
bit), torch and MKL pick theirs by CPU capability and vendor, so the same code gives different last bits on
different CPUs: a fixture of exact numbers holds for the numerics it was recorded on. Each fixture therefore keeps
one record per signature; a machine with a signature of its own is recorded with the reference code (the command is
in each test file's docstring)."""

import numpy as np
import torch


def numerics_signature() -> str:
    """CPU vendor, numpy's enabled AVX512 extensions and torch's CPU capability ('AuthenticAMD numpy:- torch:AVX2')."""
    vendor = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            vendor = next((line.split(":", 1)[1].strip() for line in f if line.startswith("vendor_id")), vendor)
    except OSError:
        pass
    features = np._core._multiarray_umath.__cpu_features__
    avx512 = ",".join(sorted(k for k, on in features.items() if on and k.startswith("AVX512"))) or "-"
    return f"{vendor} numpy:{avx512} torch:{torch.backends.cpu.get_cpu_capability()}"


# the records written before signatures were kept: on the machine of their commit, signature not recorded
UNRECORDED = "unrecorded"
