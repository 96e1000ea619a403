"""Episode pictures for people: a GIF or a PNG strip with the instruction written on it."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

BANNER_LINES = 3
LINE_HEIGHT = 12


def annotate(frame: np.ndarray, lines: list[str]) -> Image.Image:
    """Frame with a black banner above it carrying the given text lines."""
    h, w = frame.shape[:2]
    font = ImageFont.load_default()
    wrapped: list[str] = []
    for line in lines:
        wrapped += textwrap.wrap(line, width=max(20, w // 6)) or [""]
    banner = LINE_HEIGHT * max(BANNER_LINES, len(wrapped)) + 4
    canvas = Image.new("RGB", (w, h + banner), (0, 0, 0))
    canvas.paste(Image.fromarray(frame), (0, banner))
    draw = ImageDraw.Draw(canvas)
    for k, text in enumerate(wrapped):
        draw.text((3, 2 + k * LINE_HEIGHT), text, fill=(255, 255, 255), font=font)
    return canvas


def episode_images(record) -> list[Image.Image]:
    frames = list(record.frames) + [record.final_frame]
    images = []
    for t, frame in enumerate(frames):
        k = min(t, len(record.stages) - 1)
        status = f"step {t}  stage {record.stages[k] if t < len(record.stages) else 'end'}"
        if t == len(frames) - 1:
            status = f"step {t}  {'SUCCESS' if record.success else 'FAILED'}"
        lines = [record.instruction]
        if record.low_level_instructions and record.low_level_instructions[k] != record.instruction:
            lines.append(f"sub-goal: {record.low_level_instructions[k]}")
        lines.append(status)
        images.append(annotate(frame, lines))
    return images


def save_episode(record, out, strip_frames: int = 8, fps: int = 10) -> Path:
    """GIF (.gif, every step, real time at 10 Hz) or a PNG strip (.png, strip_frames frames)."""
    return save_images(episode_images(record), out, strip_frames, fps)


def save_images(images: list[Image.Image], out, strip_frames: int = 8, fps: int = 10) -> Path:
    """Annotated frames as a GIF (.gif, every frame at `fps`) or a PNG strip (.png, strip_frames
    frames spread over the episode)."""
    out = Path(out)
    if out.suffix.lower() not in (".gif", ".png"):
        raise ValueError(f"output must end in .gif or .png, got {str(out)!r}")
    if not images:
        raise ValueError("no frames to save")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    else:
        idx = np.linspace(0, len(images) - 1, min(strip_frames, len(images))).round().astype(int)
        picked = [images[i] for i in idx]
        width = sum(im.width for im in picked)
        strip = Image.new("RGB", (width, max(im.height for im in picked)))
        x = 0
        for im in picked:
            strip.paste(im, (x, 0))
            x += im.width
        strip.save(out)
    return out
