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


def git_commit(paths: tuple[str, ...] | list[str], cwd: str | Path | None = None, short: bool = False) -> str:
    """HEAD of the checkout holding `cwd` (default: this package's), with "+dirty" when any of
    `paths` (relative to the checkout's top) has uncommitted changes: a result must not claim a
    commit it did not run. "unknown" outside a git checkout."""
    import subprocess

    here = Path(cwd) if cwd is not None else Path(__file__).resolve().parent
    try:
        def git(*args):
            return subprocess.run(["git", *args], capture_output=True, text=True, cwd=here, check=True).stdout.strip()

        sha = git("rev-parse", *(["--short"] if short else []), "HEAD")
        top = git("rev-parse", "--show-toplevel")
        dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", *paths], cwd=top).returncode
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
