"""`lcb bag render BAG --out ep.gif`: a recorded episode as pictures, with what the planner said.

Each camera frame is drawn with the request, the planner's newest reply when the frame was taken
(`planner/reply`, so a re-plan shows the moment it lands), and the step from `task/status`, marked
HOLD when the policy's action for that frame was zero motion (no, stale or foreign latent) and
SUCCESS once the task's check passed. Everything comes from the bag, in its log-time order: the
picture is of what the runtime saw, not of a re-simulation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

TOPICS = ("camera/image_raw", "instruction", "planner/reply", "task/status", "action")


@dataclass
class Frame:
    """One camera frame of a bag and the state of the episode around it."""

    rgb: np.ndarray              # (H, W, 3) uint8
    stamp_ns: int
    instruction: str
    reply: str                   # the newest planner reply logged before the frame ('' = none yet)
    step: int | None             # step of the newest task/status not after the frame (None: none yet)
    success: bool
    held: bool | None = None     # the action stamped with this frame was zero (None: no action found)

    def lines(self) -> list[str]:
        step = "step ?" if self.step is None else f"step {self.step}"
        marks = ("  HOLD" if self.held else "") + ("  SUCCESS" if self.success else "")
        return [self.instruction, f"planner: {self.reply}" if self.reply else "planner: (no reply yet)",
                step + marks]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def episode_frames(bag) -> list[Frame]:
    """The bag's camera frames with the instruction, reply, status and hold each one saw.

    Status and action are matched to a frame by stamp (both carry the stamp of the observation
    they belong to); the reply and instruction, which carry none, by log time."""
    import bisect

    from lcb_msgs_py.codecs import image_from_msg
    from lcb_msgs_py.status import status_from_msg
    from lcb_ros import bags

    frames: list[Frame] = []
    held_at: dict[int, bool] = {}
    statuses: list[tuple[int, int, bool, str]] = []   # (stamp, step, success, instruction)
    replies: list[tuple[int, str]] = []               # (log time, text)
    frame_log_ns: list[int] = []
    instruction = ""
    for topic, _, log_ns, msg in bags.iter_messages(bag, list(TOPICS)):
        if topic == "instruction":
            instruction = msg.data
        elif topic == "planner/reply":
            replies.append((log_ns, msg.data))
        elif topic == "task/status":
            status, stamp = status_from_msg(msg)
            statuses.append((stamp, status.step, status.success, status.instruction))
        elif topic == "action":
            held_at[_stamp(msg)] = msg.vector.x == 0.0 and msg.vector.y == 0.0
        else:
            frames.append(Frame(np.array(image_from_msg(msg)), _stamp(msg), instruction, "", None, False))
            frame_log_ns.append(log_ns)
    if not frames:
        raise ValueError(f"bag {str(bag)!r} holds no camera frames")
    statuses.sort()
    stamps = [s[0] for s in statuses]
    start_ns = stamps[0] if stamps else None
    reply_log = [r[0] for r in replies]
    for frame, log_ns in zip(frames, frame_log_ns):
        j = bisect.bisect_right(reply_log, log_ns) - 1      # the newest reply logged before the frame
        if j >= 0:
            before = start_ns is not None and replies[j][0] < start_ns
            frame.reply = replies[j][1] + (" (a reply from before this episode)" if before else "")
        k = bisect.bisect_right(stamps, frame.stamp_ns) - 1   # the newest status not after the frame
        if k >= 0:
            _, frame.step, frame.success, requested = statuses[k]
            frame.instruction = frame.instruction or requested
        frame.held = held_at.get(frame.stamp_ns)
    return frames


def render_bag(bag, out, every: int = 1, fps: float | None = None) -> Path:
    """GIF (every `every`-th frame; by default at the real-time pace of the 10 Hz camera) or PNG
    strip of a bag's episode, annotated."""
    from sim_bridge.render import annotate, save_images

    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be an int >= 1 frame, got {every!r}")
    frames = episode_frames(bag)[::every]
    return save_images([annotate(f.rgb, f.lines()) for f in frames], out, fps=fps or 10.0 / every)
