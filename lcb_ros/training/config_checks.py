"""Checks shared by the fine-tuning commands' configs (controller, adapt-policy, act-head): each
raises ValueError naming the bad value, before any model is loaded."""
from __future__ import annotations

from pathlib import Path


def checkpoint_dir(name: str, path: str, required: bool = True) -> None:
    """`path` is a checkpoint directory (it has config.json); '' passes when not required."""
    if (required or path) and not (path and (Path(path) / "config.json").is_file()):
        raise ValueError(f"{name} must be a {name} checkpoint directory (with config.json), got {path!r}")


def dataset_dirs(data: tuple) -> None:
    if not data:
        raise ValueError("give at least one dataset directory (data), got none")
    for d in data:
        if not Path(d).is_dir():
            raise ValueError(f"dataset directory {d!r} does not exist")


def output_dir(out: str, source: str, what: str) -> None:
    """`out` is a path other than the input checkpoint `source` (a `what`)."""
    if not out:
        raise ValueError(f"out must be a directory path, got {out!r}")
    if Path(out).resolve() == Path(source).resolve():
        raise ValueError(f"out {out!r} is the input {what}: write the result elsewhere")


def positive(config, *names: str) -> None:
    for name in names:
        if getattr(config, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(config, name)!r}")
