"""`lcb data from-bags`: recorded episode bags -> the demonstration dataset format of `sim_bridge.dataset`.

So episodes run through ROS (by any policy, or teleoperated) can train the next model with the
same loaders as `lcb data generate` output.

Alignment. Observation t of an episode is the image, effector pose and target, and task status that
the sim bridge stamped with the same sim time s_t (status.step == t). Its action is the action
message stamped s_t (the policy's answer to observation t; the last one if several). Where no
action answers an observation (the bridge stepped with a missed or late action), the action the
bridge actually applied is recovered from the commanded-target change s_t -> s_{t+1}; `meta.json`
counts both kinds (`actions_from_messages`, `actions_from_target_delta`). Camera frames travel
best-effort and a few may be lost under load: up to `max_missing_frames` (fraction of steps) are
filled with the previous frame and listed in `frames_filled`. Episodes that are not finished
(`done` never seen), lose more frames, or miss a (reliable) pose or status are skipped with the reason.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lcb_ros import bags

TOPICS = ["camera/image_raw", "ee_pose", "ee_target", "task/status", "action"]


def parse_image_size(text: str) -> tuple[int, int]:
    from sim_bridge.dataset import parse_image_size as parse

    return parse(text)


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def episode_record_from_bag(path, max_missing_frames: float = 0.02) -> tuple[object | None, dict | str]:
    """(EpisodeRecord, extra meta) of one bag, or (None, reason it cannot be converted)."""
    from lcb_msgs_py import codecs
    from lcb_msgs_py.status import status_from_msg
    from sim_bridge.oracle import EpisodeRecord

    info = bags.read_bag_info(path)
    if info.episode is None:
        return None, "no lcb episode metadata (not written by recorder_node?)"
    images, poses, targets, actions, statuses = {}, {}, {}, {}, {}
    for topic, _, _, msg in bags.iter_messages(path, TOPICS):
        if topic == "task/status":
            st, stamp = status_from_msg(msg)
            if st.episode == info.episode.episode_id:
                statuses[st.step] = (stamp, st)
        elif topic == "camera/image_raw":
            images[_stamp(msg)] = codecs.image_from_msg(msg)
        elif topic == "ee_pose":
            poses[_stamp(msg)] = codecs.pose_from_msg(msg)
        elif topic == "ee_target":
            targets[_stamp(msg)] = codecs.pose_from_msg(msg)
        else:
            actions[_stamp(msg)] = codecs.action_from_msg(msg)  # later ones win
    final = [st for _, st in statuses.values() if st.done]
    if not final:
        return None, "episode not finished in this bag (no status with done=true)"
    steps = final[0].step
    missing = [t for t in range(steps + 1) if t not in statuses]
    if missing:
        return None, f"task status missing for steps {missing[:5]}"
    stamps = [statuses[t][0] for t in range(steps + 1)]
    for name, table in (("ee_pose", poses), ("ee_target", targets)):  # reliable topics: never lost
        lost = [t for t, s in enumerate(stamps) if s not in table]
        if lost:
            return None, f"{name} missing for steps {lost[:5]}"
    # Camera frames are best-effort (sensor QoS) and can be lost in transport under load; a few
    # are filled with the previous frame (10 Hz frames barely differ) and listed in meta.json.
    lost = [t for t, s in enumerate(stamps) if s not in images]
    if len(lost) > max_missing_frames * (steps + 1) or len(lost) == steps + 1:
        return None, (f"image missing for {len(lost)} of {steps + 1} steps (first: {lost[:5]}); more than "
                      f"{max_missing_frames:.0%} (dropped in transport?)")
    for t in lost:
        donor = next((stamps[u] for u in [*range(t - 1, -1, -1), *range(t + 1, steps + 1)] if stamps[u] in images))
        images[stamps[t]] = images[donor]
    first = statuses[0][1]
    rec = EpisodeRecord(family=first.family, seed=first.seed, instruction=first.instruction,
                        success=final[0].success, steps=steps, task_goal={},
                        low_level_instructions_ordered=[], clip_count=final[0].clip_count)
    from_msgs = 0
    for t in range(steps):
        s, st = stamps[t], statuses[t][1]
        if s in actions:
            action, from_msgs = actions[s], from_msgs + 1
        else:  # what the bridge applied: the change of the commanded target (board clip aside)
            action = (targets[stamps[t + 1]] - targets[s]).astype(np.float32)
        rec.frames.append(images[s])
        rec.actions.append(np.asarray(action, np.float32))
        rec.effector_xy.append(poses[s])
        rec.effector_target_xy.append(targets[s])
        rec.low_level_instructions.append(st.low_level_instruction)
        rec.stages.append(st.stage)
        if not rec.low_level_instructions_ordered or rec.low_level_instructions_ordered[-1] != st.low_level_instruction:
            rec.low_level_instructions_ordered.append(st.low_level_instruction)
    rec.final_frame = images[stamps[steps]]
    return rec, {"source_bag": str(path), "actions_from_messages": from_msgs,
                 "actions_from_target_delta": steps - from_msgs, "frames_filled": lost}


def bags_to_dataset(bag_root, out_dir, image_size=(160, 90), only_success=False, num_blocks=8,
                    max_missing_frames: float = 0.02) -> list[str]:
    """Convert every bag under bag_root; returns one line per bag saying what happened."""
    import json

    from sim_bridge.dataset import episode_dir, write_episode

    if not 0.0 <= max_missing_frames < 1.0:
        raise ValueError(f"max_missing_frames must be a fraction in [0, 1), got {max_missing_frames!r}")
    paths = bags.find_bags(bag_root)
    if not paths:
        raise ValueError(f"no bags (metadata.yaml) under {str(bag_root)!r}")
    lines = []
    for path in paths:
        rec, extra = episode_record_from_bag(path, max_missing_frames)
        if rec is None:
            lines.append(f"skipped {path}: {extra}")
            continue
        if only_success and not rec.success:
            lines.append(f"skipped {path}: not successful (--only-success)")
            continue
        if rec.steps == 0:
            lines.append(f"skipped {path}: zero steps")
            continue
        if episode_dir(out_dir, rec.family, rec.seed).exists():
            lines.append(f"skipped {path}: {episode_dir(out_dir, rec.family, rec.seed)} exists")
            continue
        final = write_episode(out_dir, rec, image_size, num_blocks)
        meta_path = Path(final) / "meta.json"
        meta = json.loads(meta_path.read_text())
        meta.update(extra)
        tmp = meta_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(meta, indent=1))
        tmp.replace(meta_path)  # atomic: a reader sees the old or the new meta, never half
        filled = f", {len(extra['frames_filled'])} lost frames filled" if extra["frames_filled"] else ""
        lines.append(f"wrote {final}: {rec.steps} steps, success={rec.success}{filled}")
    return lines
