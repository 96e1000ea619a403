"""The CPU a measurement ran on, read once from /proc/cpuinfo (results and benchmarks name it:
episodes on a float-rounding edge and step timings both depend on the host)."""
from __future__ import annotations

import platform
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def _first_processor() -> dict[str, str]:
    """The first processor's "key: value" lines of /proc/cpuinfo ({} where there is none)."""
    fields: dict[str, str] = {}
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return fields
    for line in lines:
        if not line.strip():
            break  # the first processor's block ends at its blank line
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_model() -> str:
    """The CPU's model name, e.g. "AMD EPYC"; platform.processor() where /proc/cpuinfo has none."""
    return _first_processor().get("model name") or platform.processor() or platform.machine()


def cpu_flags() -> set[str]:
    """The CPU's instruction-set flags (avx2, avx512f, ...); empty where /proc/cpuinfo has none."""
    return set(_first_processor().get("flags", "").split())
