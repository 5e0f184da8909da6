"""What decides the last bits of this machine's float results, for the tests that compare numbers bit for bit with
numbers recorded earlier (tests/test_tasks.py, tests/test_identical_metrics.py).

numpy picks SIMD kernels for its transcendental functions at run time (AVX512 ones differ from AVX2 ones in the last
bit), torch and MKL pick theirs by CPU capability and vendor, so the same code gives different last bits on
different CPUs: a fixture of exact numbers holds for the numerics it was recorded on. Each fixture therefore keeps
one record per signature (numerics_signature); a machine with a signature of its own is recorded with
the reference code (the command is in each test file's docstring)."""

from stabilize_utils.numerics import numerics_signature  # noqa: F401

# the records written before signatures were kept: on the machine of their commit, signature not recorded
UNRECORDED = "unrecorded"
