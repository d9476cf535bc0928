"""What this machine's CPU offers training (torch-free, so configs can ask it at import)."""

from __future__ import annotations

from pathlib import Path


def native_bf16(cpuinfo: str | None = None) -> bool:
    """Whether this CPU computes bfloat16 natively: x86's AVX512-BF16 or AMX-BF16 flags in
    ``/proc/cpuinfo`` (or in ``cpuinfo``, its text). Elsewhere torch emulates bfloat16, and
    autocast to it trains slower than float32 (docs/performance.md has the measurement)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    flags = {
        flag
        for line in cpuinfo.splitlines()
        if line.startswith("flags")
        for flag in line.partition(":")[2].split()
    }
    return bool(flags & {"avx512_bf16", "amx_bf16"})
