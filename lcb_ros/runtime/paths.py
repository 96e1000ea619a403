"""Find the package's share files (config/*.yaml, launch/) in any install.

`pip install .` and colcon put them under `<prefix>/share/lcb_ros/`; an editable install
(`pip install -e .`) drops data_files, so fall back to the source checkout next to the package.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "lcb_ros"


def share_dirs() -> list[Path]:
    """Candidate share directories, most specific first (existing ones only)."""
    candidates: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / PACKAGE)
    candidates.append(Path(sys.prefix) / "share" / PACKAGE)
    # source checkout: <repo>/lcb_ros/runtime/paths.py -> <repo>
    candidates.append(Path(__file__).resolve().parents[2])
    seen, found = set(), []
    for c in candidates:
        if c in seen:
            continue
        seen.add(c)
        if (c / "config").is_dir():
            found.append(c)
    return found


def config_file(name: str) -> Path:
    """Path of config/<name> (e.g. 'policy_node.yaml'); ValueError naming the file if absent."""
    for share in share_dirs():
        path = share / "config" / name
        if path.is_file():
            return path
    searched = [str(s / "config") for s in share_dirs()] or ["<no share/lcb_ros/config found>"]
    raise ValueError(f"config file {name!r} not found in {searched}")


def optional_config_file(name: str) -> Path | None:
    try:
        return config_file(name)
    except ValueError:
        return None
