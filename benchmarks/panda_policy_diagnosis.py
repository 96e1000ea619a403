"""Panda policy: does it fit the expert, and does it succeed alone? Per task, for one or more policies.

    python benchmarks/panda_policy_diagnosis.py --policy lcb_ros/checkpoints/panda/policy \
        --policy /work/data/panda_w/pol_wp --tasks lift_red_block,stack_red_block_on_blue_block --episodes 5

For each task and policy, on the same seeds (from --seed, away from the training data's 0..15),
each task from the home pose as `lcb data generate` starts it:
- **on-path**: the scripted expert drives; at every step the policy (conditioned on the
  instruction's text embedding) predicts on the same observation. `onpath_l1` is the mean |policy −
  expert| over the six motion inputs (action units, [−1, 1]), `grip_agree` the share of steps with
  the same gripper sign. This is how well behaviour cloning fit the expert on the expert's states.
  `wrong_instruction_l1` is the same error with the latent of another task's first training
  phrasing (`--contrast`, default: the same category's mirror task, e.g. stack blue on red for stack
  red on blue): when it is no larger than `onpath_l1`, the policy does not tell the two apart.
- **alone**: the policy drives to success or the 360-step budget (`success`). For tasks that grasp
  (lift, rotate, stack, place in drawer), `grasp_cm` is the horizontal distance from the TCP to the
  named block when the policy first closes the hand (mean over the episodes that closed it): is it
  imprecise, or at the wrong block?
A low on-path error with a low success is compounding error or a shortcut feature (docs/panda.md).
Writes results/{--name}.{json,md}.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from panda_chains_eval import git_commit  # noqa: E402
from sim_common import RESULTS, machine_info  # noqa: E402

DEFAULT_TASKS = ("lift_red_block,rotate_blue_block_left,push_pink_block_right,stack_red_block_on_blue_block,"
                 "place_blue_block_in_drawer,open_drawer,move_slider_left,turn_on_led")


GRASPING = ("lift_block", "rotate_block", "stack_block", "place_in_drawer")


def contrast_task(task: str) -> str:
    """The nearest task in meaning: a stack with its two blocks swapped, the opposite direction
    (left/right, open/close, on/off), or the next colour (lift, place in drawer)."""
    import re

    stack = re.fullmatch(r"stack_(\w+)_block_on_(\w+)_block", task)
    if stack:
        return f"stack_{stack.group(2)}_block_on_{stack.group(1)}_block"
    for a, b in (("left", "right"), ("open", "close"), ("_on_", "_off_")):
        if a in task or b in task:
            return task.replace(a, "\0").replace(b, a).replace("\0", b)
    colours = ("red", "blue", "pink")
    colour = next(c for c in colours if c in task)
    return task.replace(colour, colours[(colours.index(colour) + 1) % 3])


def on_path(env, runner, encoder, task: str, seed: int) -> tuple[list, list, int, int]:
    from sim_bridge.panda.experts import make_expert
    from sim_bridge.panda.phrasings import phrasings

    obs = env.reset(seed=seed, task=task)
    z = encoder.encode_one(obs.instruction)
    z_other = encoder.encode_one(phrasings(contrast_task(task), "train")[0])
    expert = make_expert(task)
    expert.reset(env)
    errors, wrong, agree, done = [], [], 0, False
    while not done:
        want = expert.act(env).astype(np.float32)
        got = runner.act(obs, z, 0.0).action
        errors.append(float(np.abs(got[:6] - want[:6]).mean()))
        wrong.append(float(np.abs(runner.act(obs, z_other, 0.0).action[:6] - want[:6]).mean()))
        agree += int(np.sign(got[6]) == np.sign(want[6]))
        obs, _, done, _ = env.step(want)
    return errors, wrong, agree, len(errors)


def alone(env, runner, encoder, task: str, seed: int) -> tuple[bool, float | None]:
    from sim_bridge.panda.tasks import make_task

    spec = make_task(task)
    block = spec.block if spec.category in GRASPING else None
    obs = env.reset(seed=seed, task=task)
    z = encoder.encode_one(obs.instruction)
    runner.reset()
    done, grasp_cm, info = False, None, {"success": False}
    while not done:
        action = runner.act(obs, z, 0.0).action
        if block and grasp_cm is None and action[6] < 0 and obs.proprio[14] >= 0:  # first close
            state = env.state()
            grasp_cm = 100 * float(np.linalg.norm(state.tcp_pos[:2] - state.blocks[block].pos[:2]))
        obs, _, done, info = env.step(action)
    return bool(info["success"]), grasp_cm


def diagnose(policy: str, tasks, seeds) -> dict:
    from lcb_ros.policy.panda_runner import load_runner
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig

    runner = load_runner(policy, num_threads=1)
    encoder = TextEncoder.load()
    env = PandaEnv(PandaEnvConfig(render=True))
    out = {}
    try:
        for task in tasks:
            errors, wrong, agree, steps, wins, grasps = [], [], 0, 0, 0, []
            for seed in seeds:
                e, w, a, n = on_path(env, runner, encoder, task, seed)
                errors, wrong = errors + e, wrong + w
                agree, steps = agree + a, steps + n
                ok, g = alone(env, runner, encoder, task, seed)
                wins += int(ok)
                if g is not None:
                    grasps.append(g)
            out[task] = {"onpath_l1": round(float(np.mean(errors)), 4), "contrast": contrast_task(task),
                         "wrong_instruction_l1": round(float(np.mean(wrong)), 4),
                         "grip_agree": round(agree / steps, 3),
                         "success": round(wins / len(seeds), 3), "episodes": len(seeds),
                         "grasp_cm": round(float(np.mean(grasps)), 2) if grasps else None,
                         "grasps": len(grasps)}
            print(policy, task, out[task], flush=True)
    finally:
        env.close()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", action="append", required=True, help="panda policy dir (repeat to compare)")
    p.add_argument("--tasks", default=DEFAULT_TASKS, help="comma list of task names")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--seed", type=int, default=900, help="first seed (training data uses 0..15)")
    p.add_argument("--name", default="panda_policy_diagnosis")
    args = p.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    tasks = [t for t in args.tasks.split(",") if t]
    seeds = list(range(args.seed, args.seed + args.episodes))
    t0 = time.perf_counter()
    results = {pol: diagnose(pol, tasks, seeds) for pol in args.policy}
    payload = {"benchmark": args.name, "commit": git_commit(), "machine": machine_info(),
               "command": "python benchmarks/panda_policy_diagnosis.py " + " ".join(sys.argv[1:]),
               "seeds": seeds, "wall_seconds": round(time.perf_counter() - t0, 1), "policies": results}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(payload, indent=1) + "\n")
    head = "| task | " + " | ".join(f"policy {i + 1}: on-path L1 (other instr.) / grip / alone / grasp cm"
                                   for i in range(len(args.policy)))
    lines = [head + " |", "|---|" + "---|" * len(args.policy)]
    for t in tasks:
        cells = []
        for pol in args.policy:
            r = results[pol][t]
            g = "–" if r["grasp_cm"] is None else f"{r['grasp_cm']:.1f}"
            cells.append(f"{r['onpath_l1']:.3f} ({r['wrong_instruction_l1']:.3f}) / {r['grip_agree']:.2f} / "
                         f"{r['success']:.2f} / {g}")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    legend = "\n".join(f"- policy {i + 1}: `{pol}`" for i, pol in enumerate(args.policy))
    legend += "\n- other instr.: " + ", ".join(f"{t} → {contrast_task(t)}" for t in tasks)
    md = (f"# {args.name}\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} × "
          f"{payload['machine']['cores']} · seeds {seeds[0]}..{seeds[-1]} · {payload['wall_seconds']:.0f} s\n\n"
          f"`{payload['command']}`\n\n{legend}\n\n" + "\n".join(lines) + "\n")
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
