"""`<ACT>` states as `lcb eval` meets them, and a z_ACT head refined on them.

Why: `lcb train act-head` fits the head on training conversations (every template form, the
explain-first follow-ups, re-plans with a previous step). `lcb eval` and the planner node ask
differently: one templated request on the episode's first frame, in short mode. The head's error
on the policy's side of the bridge is what the policy reads, and the policy's goal head turned
out to be sensitive to it: on 100 block-next-to-block boards phase G's z_ACT put the goal point on
the side the instruction names in 58, the text embedding in 91, though a linear probe read the
side from z_ACT on 98 (benchmarks/next_to_direction.py). A head refined on states collected the
way they are used put it there in 82 (docs/results.md, "The z_ACT head fitted on `lcb eval`'s
requests").

The episodes are the simulator's, seeded with `lcb eval`'s formula (EvalConfig.seed_for), so a
seed names the same boards in both; keep the fit's seed apart from the seeds you evaluate on.
"""
from __future__ import annotations

import torch


def collect_episode_states(planner, encoder, families, episodes: int, seed: int,
                           num_blocks: int = 8, mode: str = "short", progress: bool = False,
                           paraphrase_share: float = 0.0) -> dict:
    """Plan on the first frame of `episodes` episodes per family, as `lcb eval --methods lcb` asks.

    planner: an inference Planner (lcb_ros.planner.Planner); encoder: the TextEncoder; mode: the
    planner mode, as `lcb eval --planner-mode` (a reply that states its reasoning first moves the
    `<ACT>` state, so fit in the mode you evaluate in); progress: a tqdm bar; paraphrase_share:
    the share of episodes asked, as written, with a training paraphrase (lcb_ros/request_phrasings.py)
    instead of the simulator's instruction, drawn from one RNG seeded with `seed`. Returns hidden
    (N, H) and targets (N, D) float32 (the text embedding of the episode's ground-truth low-level
    instruction), families (N,), paraphrased (N,) bools and `skipped`: episodes whose reply had no
    `<ACT>`.
    """
    import random

    from tqdm import tqdm

    from lcb_ros.chat_data import request_message
    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.request_phrasings import train_paraphrase_request
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    cfg = EvalConfig(families=tuple(families), episodes=episodes, seed=seed, num_blocks=num_blocks,
                     planner_mode=mode)
    if not 0.0 <= paraphrase_share <= 1.0:
        raise ValueError(f"paraphrase_share must be in [0, 1], got {paraphrase_share!r}")
    env = PushingEnv(PushingEnvConfig(num_blocks=num_blocks))
    rng = random.Random(seed)
    hidden, targets, names, paraphrased, skipped = [], [], [], [], 0
    bar = tqdm(total=episodes * len(cfg.families), desc="episode states", mininterval=10, disable=not progress)
    try:
        for family in cfg.families:
            for i in range(episodes):
                bar.update(1)
                obs = env.reset(seed=cfg.seed_for(family, i), family=family)
                asked_paraphrase = paraphrase_share > 0 and rng.random() < paraphrase_share
                request = request_message(family, train_paraphrase_request(env.task_info, rng) if asked_paraphrase
                                          else env.task_info.instruction, None)
                result = planner.plan(obs.rgb, [{"role": "user", "content": request}], mode=cfg.planner_mode)
                if result.act_hidden is None:
                    skipped += 1
                    continue
                hidden.append(torch.from_numpy(result.act_hidden))
                targets.append(torch.as_tensor(encoder.encode_one(obs.low_level_instruction)))
                names.append(family)
                paraphrased.append(asked_paraphrase)
    finally:
        bar.close()
        env.close()
    if len(hidden) < 2:
        raise ValueError(f"only {len(hidden)} of {episodes * len(cfg.families)} episodes got a reply with "
                         f"<ACT> from this planner: no head to fit")
    return {"hidden": torch.stack(hidden).float(), "targets": torch.stack(targets).float(),
            "families": names, "paraphrased": paraphrased, "skipped": skipped}


def refine_head_on_states(planner_model, states: dict, policy, slot_weight: float, seed: int,
                          holdout_share: float = 0.2) -> dict:
    """Refine planner_model.act_head in place from its current weights (head_fit.refine_for_policy:
    the standardised error + slot_weight x the block-choice KL) on the states of all but a held-out
    share of the instructions, which measure it. states: as collect_episode_states returns them.
    Returns what to log."""
    import torch.nn.functional as F

    from lcb_ros.training.head_fit import _instruction_ids, refine_for_policy
    from lcb_ros.training.losses import alignment_loss

    hidden, targets = states["hidden"], states["targets"]
    ids = _instruction_ids(targets)
    n_ids = int(ids.max()) + 1
    gen = torch.Generator().manual_seed(seed)
    held = torch.isin(ids, torch.randperm(n_ids, generator=gen)[:int(holdout_share * n_ids)])
    if held.all():
        raise ValueError(f"holdout_share {holdout_share!r} leaves no instruction to fit on")
    head, scale = planner_model.act_head, policy.latent_std.detach().float()
    is_next_to = torch.tensor([f == "block_next_to_block" for f in states["families"]])
    is_paraphrase = torch.tensor(states["paraphrased"], dtype=torch.bool)

    def errors(tag) -> dict:
        with torch.no_grad():
            z = planner_model.z_from_hidden(hidden)
            out = {f"{tag}_error_fitted": float(alignment_loss(z[~held], targets[~held], scale))}
            if held.any():
                out[f"{tag}_error_heldout"] = float(alignment_loss(z[held], targets[held], scale))
            if is_next_to.any():
                out[f"{tag}_error_next_to"] = float(alignment_loss(z[is_next_to], targets[is_next_to], scale))
            if (held & is_paraphrase).any():
                out[f"{tag}_error_heldout_paraphrased"] = float(
                    alignment_loss(z[held & is_paraphrase], targets[held & is_paraphrase], scale))
        return out

    logs = {"rows": len(hidden), "instructions": n_ids, "heldout_instructions": int(ids[held].unique().numel()),
            "skipped_episodes": states["skipped"], **errors("before")}
    start = {"weight": head.weight.detach().T.float().clone(), "bias": head.bias.detach().float().clone()}
    with torch.enable_grad():
        refined = refine_for_policy(start, hidden[~held], targets[~held], policy, slot_weight,
                                    planner_model.config.normalize_latent)
    with torch.no_grad():
        head.weight.copy_(refined["weight"].T.to(head.weight))
        head.bias.copy_(refined["bias"].to(head.bias))
    with torch.no_grad():
        cosine = float(F.cosine_similarity(planner_model.z_from_hidden(hidden), targets).mean())
    return {**logs, **errors("after"), "fit_cosine": cosine,
            **{k: v for k, v in refined.items() if k not in ("weight", "bias")}}
