"""Which sub-goal does the LCB planner ask for on a sort board?

    python benchmarks/sort_plans.py [--checkpoint DIR] [--episodes 10] [--seed 3] [--mode short] [--name sort_plans]

`lcb eval --families sort` says only that an episode failed. This separates the planner's part:
the scripted expert drives the first `--episodes` sort episodes of `lcb eval --seed S` (so the
boards are the states a policy that did the right thing would visit), and every `--replan-every`
steps the planner is asked as `lcb eval --methods lcb` asks it (`LCBConditioner`). Its z_ACT is
read two ways:
- decoded: the nearest of the board's sub-goal texts ("push the {block} to the {corner}", each
  block on the board x 4 corners), by mean squared distance in the policy's standardised latent
  units, the space the policy reads z in;
- the policy's choice: the block its block-slot selection moves under z_ACT (what it would push).
Each is compared with the simulator's current sub-goal: the block, the corner, both, and
"useful" = a block of an assigned colour not yet in its corner, sent to its colour's corner
(progress, in any order). In full mode the reply's text is read too: whether the step it names
is the current one, and whether it names no push at all (the sort request restated). The first
plan of an episode is counted apart, since only it sees the board before any block has moved. Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402

MEASURES = ("block", "corner", "exact", "useful", "policy_block")
CHECK_COUNTS = ("groups", "groups_corner_right", "checks", "checks_right", "said_in", "truly_not_in", "not_in_said")


def progresses(task, state, block: str, corner: str) -> bool:
    """Pushing `block` to `corner` is a step of the task's own colour-to-corner assignment."""
    assigned = task.assignment.get(block.split()[0])
    return assigned == corner and not task.block_in_corner(state, block, corner)


def check_counts(task, state, reply: str) -> dict:
    """How right a checked reply's checks are (PlannerConfig.sort_checks; zeros for other replies):
    colour groups whose corner is the task's, block checks whose "in" / "not in" is what the board
    says of the corner the reply named (reading the scene, apart from reading the request), and of
    the blocks truly not in that corner, how many the reply said were not in."""
    from lcb_ros.sort_checks import read_checks

    n = dict.fromkeys(CHECK_COUNTS, 0)
    for colour, corner, said in read_checks(reply):
        n["groups"] += 1
        n["groups_corner_right"] += task.assignment.get(colour) == corner
        for block, said_in in said:
            if block not in state.blocks:
                continue
            truly_in = task.block_in_corner(state, block, corner)
            n["checks"] += 1
            n["checks_right"] += said_in == truly_in
            n["said_in"] += said_in
            n["truly_not_in"] += not truly_in
            n["not_in_said"] += not truly_in and not said_in
    return n


def checks_steps(reply: str) -> set[str]:
    """The steps a checked reply's own checks point to: each block its first group with a block
    said not in its corner says so of, sent to that corner (the training replies take either
    unplaced block of that group). Whether the reply then names one separates its decision from
    its reading of the board."""
    from lcb_ros.sort_checks import read_checks

    for _, corner, said in read_checks(reply):
        left = [block for block, said_in in said if not said_in]
        if left:
            return {f"push the {block} to the {corner}" for block in left}
    return set()


def left_agrees(reply: str) -> tuple[int, int]:
    """(groups with a "Left: ..." sentence, of those whose blocks are the ones the group's checks
    said not in) for a copy_left reply; (0, 0) for the other forms."""
    from lcb_ros.sort_checks import read_checks, read_left

    pairs = list(zip(read_checks(reply), read_left(reply)))
    return len(pairs), sum(sorted(b for b, said_in in said if not said_in) == sorted(left) for (_, _, said), left in pairs)


def episode_plans(env, expert_factory, conditioner, policy, encoder, seed: int, replan_every: int) -> list[dict]:
    import numpy as np
    import torch

    from lcb_ros.chat_data import step_from_reply
    from lcb_ros.training.head_fit import slot_choice
    from sim_bridge.constants import BLOCKS_8, CORNERS

    obs = env.reset(seed=seed, family="sort")
    expert = expert_factory()
    expert.reset(env)
    request = env.task_info.instruction
    conditioner.reset(env.task_info, request, env.describe_scene())
    task = env.task
    candidates = [(b, c) for b in sorted(env.block_positions()) for c in CORNERS]   # the sort task's sub-goals
    texts = [f"push the {b} to the {c}" for b, c in candidates]
    cand_z = policy.standardize_latent(torch.from_numpy(encoder.encode(texts)))      # (C, D)
    rows, done, t = [], False, 0
    while not done:
        if t % replan_every == 0 and obs.low_level_instruction:
            state = env.state()
            true_block = task.current_block(state)
            true_corner = task.assignment[true_block.split()[0]]
            plan = conditioner.plan(obs, request)
            row = {"step": t, "truth": obs.low_level_instruction, "reply": plan.text, "acted": plan.latent is not None}
            stated = step_from_reply(plan.text)
            row.update(check_counts(task, state, plan.text))
            row["follows_checks"] = stated is not None and stated in checks_steps(plan.text)
            row["left_sentences"], row["left_agrees"] = left_agrees(plan.text)
            row["copies_left"] = stated is not None and stated == left_step(plan.text)
            row["stated"] = stated
            row["stated_right"] = stated is not None and stated == obs.low_level_instruction.strip().rstrip(".")
            if plan.latent is not None:
                z = torch.from_numpy(np.asarray(plan.latent, np.float32))[None]          # (1, D)
                dist = ((cand_z - policy.standardize_latent(z)) ** 2).mean(1)            # (C,)
                best = int(dist.argmin())
                block, corner = candidates[best]
                moved = int(slot_choice(policy, z)[0, 0].argmax())                       # slot index, BLOCKS_8 order
                row.update(decoded=texts[best], block=block == true_block, corner=corner == true_corner,
                           exact=(block, corner) == (true_block, true_corner),
                           useful=progresses(task, state, block, corner),
                           policy_block=BLOCKS_8[moved] == true_block)
            rows.append(row)
        obs, _, done, info = env.step(expert.act(env))
        t += 1
        done = done or bool(info.get("success"))
    return rows


def first_left(reply: str) -> tuple[str, list[str]] | None:
    """The reply's verdict (copy_left, copy_left_all, copy_all): (its group's corner, the blocks)
    of the first "Left:" sentence that is not "none"; None for the other forms."""
    from lcb_ros.sort_checks import read_checks, read_left

    return next(((corner, left) for (_, corner, _), left in zip(read_checks(reply), read_left(reply)) if left), None)


def left_step(reply: str) -> str | None:
    """The step the reply's verdict points to: its first block, sent to its group's corner."""
    verdict = first_left(reply)
    return None if verdict is None else f"push the {verdict[1][0]} to the {verdict[0]}"


def summarise(rows: list[dict]) -> dict:
    acted = [r for r in rows if r["acted"]]
    out = {"plans": len(rows), "acted": len(acted)}
    for m in MEASURES:
        out[m] = sum(r[m] for r in acted) / len(acted) if acted else float("nan")
    # full mode: does the reply's text name the current step (short replies name none)?
    out["stated_right"] = sum(r["stated_right"] for r in rows) / len(rows) if rows else float("nan")
    out["stated_request"] = sum(r["stated"] is not None and not r["stated"].startswith("push ") for r in rows) / \
        len(rows) if rows else float("nan")
    out.update({k: sum(r[k] for r in rows) for k in CHECK_COUNTS})
    for k in ("follows_checks", "left_sentences", "left_agrees", "copies_left"):
        out[k] = sum(r.get(k, 0) for r in rows)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "lcb_ros" / "checkpoints" / "default"),
                    help="directory with planner/ and policy/")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=3, help="lcb eval --seed whose sort episodes are replayed")
    ap.add_argument("--replan-every", type=int, default=40)
    ap.add_argument("--mode", choices=("short", "full"), default="short")
    ap.add_argument("--threads", type=int, default=2)
    from sim_bridge.constants import SORT_UNNAMED

    ap.add_argument("--sort-unnamed", choices=SORT_UNNAMED, default="cheapest",
                    help="the expert's corners for an unnamed sort request (PushingEnvConfig.sort_unnamed): "
                         "the benchmark's cheapest, or the fixed map a planner trained on such data uses")
    ap.add_argument("--name", default="sort_plans")
    args = ap.parse_args()
    if args.episodes < 1 or args.replan_every < 1:
        raise SystemExit(f"--episodes and --replan-every must be >= 1, got {args.episodes}, {args.replan_every}")

    import torch

    from lcb_ros.evaluation.conditioners import LCBConditioner
    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.planner import Planner
    from lcb_ros.policy import PolicyModel
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge.experts import make_expert
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    ck = Path(args.checkpoint)
    conditioner = LCBConditioner(Planner.from_pretrained(ck / "planner"), args.mode)
    policy = PolicyModel.from_pretrained(ck / "policy").eval()
    if policy.slots is None:
        raise SystemExit(f"policy {ck / 'policy'} has no block slots: its block choice cannot be read")
    encoder = TextEncoder.load()
    cfg = EvalConfig(families=("sort",), episodes=args.episodes, seed=args.seed)
    env = PushingEnv(PushingEnvConfig(num_blocks=cfg.num_blocks, sort_unnamed=args.sort_unnamed))
    episodes = []
    try:
        for i in range(args.episodes):
            seed = cfg.seed_for("sort", i)
            rows = episode_plans(env, lambda: make_expert("sort"), conditioner, policy, encoder, seed, args.replan_every)
            episodes.append({"seed": seed, "instruction": env.task_info.instruction, "plans": rows})
            print(f"episode {i} seed {seed}: {summarise(rows)}", flush=True)
    finally:
        env.close()
    all_rows = [r for e in episodes for r in e["plans"]]
    first = [e["plans"][0] for e in episodes if e["plans"]]
    later = [r for e in episodes for r in e["plans"][1:]]
    parts = {"first plan": summarise(first), "later plans": summarise(later), "all plans": summarise(all_rows)}
    seconds = round(time.perf_counter() - t0, 1)
    command = (f"python benchmarks/sort_plans.py --checkpoint {args.checkpoint} --episodes {args.episodes} "
               f"--seed {args.seed} --replan-every {args.replan_every} --mode {args.mode} "
               f"--sort-unnamed {args.sort_unnamed} --name {args.name}")
    lines = [f"`{command}`; {seconds} s.", "",
             "| plans | n | block right | corner right | both right | useful (progress in any order) | the policy's block choice right "
             "| reply names the current step | reply names no push |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in parts.items():
        lines.append(f"| {name} | {s['acted']} of {s['plans']} | {s['block']:.2f} | {s['corner']:.2f} | {s['exact']:.2f} | "
                     f"{s['useful']:.2f} | {s['policy_block']:.2f} | {s['stated_right']:.2f} | {s['stated_request']:.2f} |")
    c = parts["all plans"]
    if c["groups"]:
        lines += ["", "| checked replies (all plans) | colour groups | group's corner is the task's | block checks "
                  "| check right | said \"in\" | truly not in | of those, said \"not in\" | step is a \"not in\" block of its checks' first such group | \"Left:\" sentences that agree with their checks | step is the first name of the first \"Left:\" with one |",
                  "|---|---|---|---|---|---|---|---|---|---|---|",
                  f"| {sum(r['groups'] > 0 for r in all_rows)} of {len(all_rows)} "
                  f"| {c['groups']} | {c['groups_corner_right'] / c['groups']:.2f} | {c['checks']} "
                  f"| {c['checks_right'] / max(1, c['checks']):.2f} | {c['said_in']} | {c['truly_not_in']} "
                  f"| {c['not_in_said'] / max(1, c['truly_not_in']):.2f} | {c['follows_checks']} "
                  f"| {c['left_agrees']} of {c['left_sentences']} | {c['copies_left']} |"]
    counts: dict[str, int] = {}
    for r in all_rows:
        if r["acted"]:
            counts[r["decoded"]] = counts.get(r["decoded"], 0) + 1
    top = sorted(counts.items(), key=lambda kv: -kv[1])[:5]
    lines += ["", "Decoded: z_ACT's nearest sub-goal text among the board's (block x corner) in the policy's "
              "standardised latent space. Most decoded: " + "; ".join(f"\"{k}\" {v}" for k, v in top) + ".",
              "The last two columns are over all plans and read the reply's text (full mode; a short reply "
              "names no step): the step it says it will do is the simulator's current one; it says it will "
              "do something other than a push (e.g. the sort request restated)."]
    jpath, mpath = save(args.name, {"command": command, "seconds": seconds, "summary": parts, "episodes": episodes},
                        "\n".join(lines))
    print("\n".join(lines))
    print(f"saved {jpath} and {mpath}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
