"""A PNG strip of a recorded Panda episode: static and wrist camera frames with the instruction."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def save_strip(record, out, frames: int = 6) -> Path:
    """Write `frames` evenly spaced steps (static on top, wrist camera below) to `out` (.png)."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"output must end in .png, got {str(out)!r}")
    if not record.static or record.static[0] is None:
        raise ValueError("the record has no frames: record with render=True")
    idx = np.linspace(0, len(record.static) - 1, min(frames, len(record.static))).round().astype(int)
    s = record.static[0].shape[0]
    canvas = Image.new("RGB", (s * len(idx), s + s // 2 + 20), "white")
    for k, i in enumerate(idx):
        canvas.paste(Image.fromarray(record.static[i]), (k * s, 20))
        wrist = Image.fromarray(record.gripper[i]).resize((s // 2, s // 2))
        canvas.paste(wrist, (k * s + s // 4, s + 20))
    verdict = "success" if record.success else "failure"
    ImageDraw.Draw(canvas).text((4, 4), f"{record.family}: \"{record.instruction}\" -> {verdict} in {record.steps} steps", fill="black")
    out.parent.mkdir(parents=True, exist_ok=True)
    canvas.save(out)
    return out
