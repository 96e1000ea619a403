"""The z_ACT latent as std_msgs/Float32MultiArray with a labelled layout.

A Float32MultiArray has no header, and a separate stamp topic could be paired with the wrong
latent. So the metadata rides in the layout itself, as extra dimensions of size 1 whose labels
are `key=value`: the array stays a valid row-major layout of exactly `dim` floats, the message
is atomic, and `ros2 topic echo planner/act_latent` shows the metadata in plain text:

    layout.dim[0] = {label: "z_act",                  size: D, stride: D}
    layout.dim[1] = {label: "stamp_ns=12300000000",   size: 1, stride: 1}
    layout.dim[2] = {label: "instruction=3f2a9c0d1b7e", size: 1, stride: 1}
    layout.dim[3] = {label: "episode=4",              size: 1, stride: 1}
    layout.dim[4] = {label: "seq=17",                 size: 1, stride: 1}

`stamp_ns` is the ROS time of the image the plan was computed from, so the policy's
"latent age" is the age of the evidence behind it. `instruction` is `instruction_id(text)`
of the request it answers; the policy holds when it differs from the current instruction.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from lcb_msgs_py.codecs import MalformedMessage, as_numpy

LATENT_LABEL = "z_act"
META_KEYS = ("stamp_ns", "instruction", "episode", "seq")


def instruction_id(text: str) -> str:
    """Stable 12-hex-digit id of an instruction (whitespace at the ends ignored)."""
    return hashlib.sha1(text.strip().encode("utf-8")).hexdigest()[:12]


@dataclass(frozen=True)
class Latent:
    """A decoded latent and what it belongs to."""

    z: np.ndarray          # (D,) float32, finite
    stamp_ns: int          # ROS time of the observation it was planned from
    instruction_id: str    # instruction_id() of the request it answers
    episode: int           # episode id from task/status (-1: none yet)
    seq: int               # planner's publish counter, from 0


def latent_to_msg(z, stamp_ns: int, instruction: str, episode: int, seq: int) -> Float32MultiArray:
    """(D,) float array or tensor -> labelled Float32MultiArray. `instruction` is the id."""
    v = as_numpy(z).astype(np.float32).reshape(-1)  # (D,)
    if v.size == 0 or as_numpy(z).ndim != 1:
        raise ValueError(f"latent must be a non-empty 1-D vector, got shape {as_numpy(z).shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"latent must be finite, got {int((~np.isfinite(v)).sum())} non-finite values")
    if stamp_ns < 0 or seq < 0:
        raise ValueError(f"stamp_ns and seq must be >= 0, got {stamp_ns!r}, {seq!r}")
    if not instruction or "=" in instruction or any(c.isspace() for c in instruction):
        raise ValueError(f"instruction id must be a non-empty token, got {instruction!r}")
    msg = Float32MultiArray()
    meta = {"stamp_ns": int(stamp_ns), "instruction": instruction, "episode": int(episode), "seq": int(seq)}
    msg.layout.dim = [MultiArrayDimension(label=LATENT_LABEL, size=v.size, stride=v.size)] + [
        MultiArrayDimension(label=f"{k}={meta[k]}", size=1, stride=1) for k in META_KEYS]
    msg.layout.data_offset = 0
    msg.data = v
    return msg


def latent_from_msg(msg: Float32MultiArray, expected_dim: int | None = None) -> Latent:
    """Labelled Float32MultiArray -> Latent, or MalformedMessage naming the defect."""
    dims = list(msg.layout.dim)
    if not dims or dims[0].label != LATENT_LABEL:
        raise MalformedMessage("latent_layout", f"first dimension must be labelled {LATENT_LABEL!r}, "
                               f"got {[d.label for d in dims]}")
    n = int(dims[0].size)
    if n == 0:
        raise MalformedMessage("latent_size", "empty latent")
    if len(msg.data) != n or msg.layout.data_offset != 0:
        raise MalformedMessage("latent_size", f"layout says {n} values at offset "
                               f"{msg.layout.data_offset}, data has {len(msg.data)}")
    if expected_dim is not None and n != expected_dim:
        raise MalformedMessage("latent_size", f"expected {expected_dim} values, got {n}")
    meta = {}
    for d in dims[1:]:
        key, sep, value = d.label.partition("=")
        if sep and key in META_KEYS and d.size == 1:
            meta[key] = value
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise MalformedMessage("latent_layout", f"missing metadata {missing} in labels "
                               f"{[d.label for d in dims]}")
    try:
        stamp_ns, episode, seq = int(meta["stamp_ns"]), int(meta["episode"]), int(meta["seq"])
    except ValueError:
        raise MalformedMessage("latent_layout", f"non-integer metadata {meta}") from None
    z = np.frombuffer(msg.data, dtype=np.float32)  # (D,)
    if not np.all(np.isfinite(z)):
        raise MalformedMessage("latent_not_finite", f"{int((~np.isfinite(z)).sum())} of {n} values are NaN/Inf")
    return Latent(z=z.copy(), stamp_ns=stamp_ns, instruction_id=meta["instruction"], episode=episode, seq=seq)


# -- the policy's answer: "the goal of this latent is reached" ------------------------------
GOAL_REACHED_LABEL = "latent_seq"


def goal_reached_to_msg(stamp_ns: int, latent_seq: int):
    """std_msgs/Header: stamp = the observation on which the policy's goal head first saw its block
    at the goal; frame_id = "latent_seq=N", the latent it was acting on (so a planner that has
    planned again since can tell the event is about an older plan)."""
    from std_msgs.msg import Header

    from lcb_msgs_py.codecs import ns_to_stamp

    if latent_seq < 0:
        raise ValueError(f"latent_seq must be >= 0, got {latent_seq!r}")
    return Header(stamp=ns_to_stamp(stamp_ns), frame_id=f"{GOAL_REACHED_LABEL}={int(latent_seq)}")


def goal_reached_from_msg(msg) -> tuple[int, int]:
    """Header -> (stamp_ns, latent_seq), or MalformedMessage naming the defect."""
    from lcb_msgs_py.codecs import stamp_to_ns

    key, sep, value = msg.frame_id.partition("=")
    if key != GOAL_REACHED_LABEL or not sep or not value.isdigit():
        raise MalformedMessage("goal_reached_label", f"frame_id must be '{GOAL_REACHED_LABEL}=N', got {msg.frame_id!r}")
    return stamp_to_ns(msg.stamp), int(value)
