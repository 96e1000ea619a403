"""`lcb train act-head`: fit the z_ACT head of a trained planner again, and change nothing else.

Why a separate command: z_ACT = Linear(`<ACT>` state), and for fixed LoRA weights the best head is
a closed-form ridge solve plus the policy-aware refinement (head_fit.refine_for_policy), which
`lcb train lcb` also runs before its first and after its last step. Refitting alone needs only the
`<ACT>` states of `rows` samples (one forward pass each, no LoRA step), so more rows, another
policy or another block-choice weight costs minutes instead of a training run. The LoRA adapter,
the `<ACT>` row, the vision encoder and the projector are copied unchanged.

    lcb train act-head --planner lcb_ros/checkpoints/default/planner --data DATA/planner_l DATA/planner_train_n \\
        --out runs/planner_refit --rows 3072 --seed 0

With `--rows-from episodes` the states come instead from the first frames of simulator episodes,
asked as `lcb eval` asks (training/episode_states.py), and the current head is refined on them
rather than solved afresh; no dataset is needed:

    lcb train act-head --planner lcb_ros/checkpoints/default/planner --rows-from episodes \\
        --families lt5 --episodes 240 --episode-seed 7 --out runs/planner_eval_rows
"""
from __future__ import annotations

import json
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path

from lcb_ros.training import config_checks as checks


@dataclass
class RefitActHeadConfig:
    """Which planner's head is refit, against which policy, on which demonstrations."""

    planner: str = ""  # trained LCB planner directory
    data: tuple[str, ...] = ()  # dataset directories (lcb data generate) the conversations come from
    out: str = ""  # output planner directory (the input planner with the new head)
    policy: str = ""  # policy the latent is for ('' = the shipped default)
    rows: int = 3_072  # actionable samples whose <ACT> states the head is fit on
    slot_weight: float = 1.0  # block-choice weight of the refinement (0 = the plain ridge solve)
    batch_size: int = 8  # samples per forward pass while collecting states
    explain_first_prob: float = 0.2  # conversation forms, as in lcb train lcb
    short_prob: float = 0.5
    replan_every: int = 40  # the re-plan period long-horizon samples are asked as (ChatDataConfig)
    seed: int = 0  # sampling and ridge hold-out seed
    threads: int = 2  # torch intra-op threads
    # Where the <ACT> states come from: "conversations" (training chat samples from `data`, ridge
    # solve + refinement) or "episodes" (the first frames of simulator episodes asked as `lcb eval`
    # asks; the current head is refined, `data`, `rows` and `batch_size` are not used).
    rows_from: str = "conversations"
    families: tuple[str, ...] = ()  # rows_from="episodes": task families (empty = the five LT5 ones)
    episodes: int = 240  # rows_from="episodes": episodes per family
    # rows_from="episodes": lcb eval's base seed for the boards (EvalConfig.seed_for). Keep it apart
    # from the seeds the planner is evaluated on (the benchmark uses 0, the validation runs 3).
    episode_seed: int = 7
    planner_mode: str = "short"  # rows_from="episodes": the planner mode, as lcb eval --planner-mode
    progress: bool = True  # rows_from="episodes": a tqdm bar while the episodes are planned
    # rows_from="episodes": share of the episodes asked with a training paraphrase
    # (lcb_ros/data/paraphrases_train.json, never the evaluation's held-out split) instead of the
    # simulator's instruction, so the head meets more than the simulator's few verbs.
    paraphrase_share: float = 0.0

    def __post_init__(self):
        self.data, self.families = tuple(self.data), tuple(self.families)
        if self.rows_from not in ("conversations", "episodes"):
            raise ValueError(f"rows_from must be 'conversations' or 'episodes', got {self.rows_from!r}")
        checks.checkpoint_dir("planner", self.planner)
        checks.checkpoint_dir("policy", self.policy, required=False)
        if self.rows_from == "conversations":
            checks.dataset_dirs(self.data)
        else:
            from lcb_ros.evaluation.loop import EvalConfig

            # validates the names and the mode
            self.families = EvalConfig(families=self.families, planner_mode=self.planner_mode).families
            checks.positive(self, "episodes")
            if not 0.0 <= self.paraphrase_share <= 1.0:
                raise ValueError(f"paraphrase_share must be in [0, 1], got {self.paraphrase_share!r}")
            if self.paraphrase_share > 0:
                from lcb_ros.request_phrasings import TRAIN_PARAPHRASE_FILE, train_paraphrase_templates

                missing = [f for f in self.families if f not in train_paraphrase_templates()]
                if missing:
                    raise ValueError(f"paraphrase_share {self.paraphrase_share!r}: {TRAIN_PARAPHRASE_FILE.name} "
                                     f"has no paraphrases for {missing}")
        checks.output_dir(self.out, self.planner, "planner")
        checks.positive(self, "rows", "batch_size", "threads", "replan_every")
        if not self.slot_weight >= 0:
            raise ValueError(f"slot_weight must be >= 0, got {self.slot_weight!r}")


def refit_act_head(cfg: RefitActHeadConfig) -> dict:
    import torch

    from lcb_ros.chat_data import ChatDataConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.head_fit import warm_start_act_head
    from lcb_ros.training.lcb_batches import PlannerBatchSampler, layout_for

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    t0 = time.perf_counter()
    planner = LCBPlanner.from_pretrained(cfg.planner)
    if planner.config.interface != "act":
        raise ValueError(f"planner {cfg.planner!r} has interface {planner.config.interface!r}: only an "
                         f"LCB ('act') planner has a z_ACT head")
    layout = layout_for("pushing")
    policy = layout.load_policy(cfg.policy or layout.default_policy()).eval().requires_grad_(False)
    encoder = TextEncoder.load()
    if cfg.rows_from == "episodes":
        fit = _refine_on_episodes(cfg, planner, policy, encoder)
        return _save(cfg, planner, fit, t0)
    steps_ds = layout.step_datasets(cfg.data, policy, encoder)
    layout.check(steps_ds, planner.config)
    sampler = PlannerBatchSampler(steps_ds, planner.tokenizer, planner.config,
                                  ChatDataConfig(explain_first_prob=cfg.explain_first_prob, short_prob=cfg.short_prob,
                                                 replan_every=cfg.replan_every,
                                                 first_hop_form=planner.config.scene_text_form,
                                                 partner_form=planner.config.partner_form,
                                                 sort_checks=planner.config.sort_checks,
                                                 sort_check_form=planner.config.sort_check_form,
                                                 sort_previous_step=planner.config.sort_previous_step),
                                  {}, 0.0, cfg.seed + 7919, step_sample=layout.step_sample,
                                  image_texts=planner.image_texts)
    # fp32 states: what Planner.plan computes at run time
    fit = warm_start_act_head(planner, sampler, cfg.rows, cfg.batch_size, torch.device("cpu"), nullcontext,
                              policy.latent_std, cfg.seed, policy=policy, slot_weight=cfg.slot_weight)
    return _save(cfg, planner, fit, t0)


def _refine_on_episodes(cfg: RefitActHeadConfig, planner, policy, encoder) -> dict:
    from lcb_ros.planner.inference import Planner
    from lcb_ros.training.episode_states import collect_episode_states, refine_head_on_states

    if getattr(policy, "slots", None) is None:
        raise ValueError(f"--rows-from episodes refines with the block-choice term: policy "
                         f"{cfg.policy or 'default'!r} has no block slots")
    # The states as lcb eval and the planner node compute them (a second copy: Planner merges LoRA in place).
    runtime = Planner.from_pretrained(cfg.planner)
    states = collect_episode_states(runtime, encoder, cfg.families, cfg.episodes, cfg.episode_seed,
                                    mode=cfg.planner_mode, progress=cfg.progress,
                                    paraphrase_share=cfg.paraphrase_share)
    fit = refine_head_on_states(planner, states, policy, cfg.slot_weight, cfg.seed)
    print(f"act-head: {fit['rows']} episode rows of {fit['instructions']} instructions; standardised error "
          f"held out {fit['before_error_heldout']:.4f} -> {fit['after_error_heldout']:.4f}, block next to block "
          f"{fit.get('before_error_next_to', float('nan')):.4f} -> {fit.get('after_error_next_to', float('nan')):.4f}",
          flush=True)
    return fit


def _save(cfg: RefitActHeadConfig, planner, fit: dict, t0: float) -> dict:
    out = Path(cfg.out)
    planner.save_pretrained(out)
    source = Path(cfg.planner) / "training.json"
    if source.is_file():   # the LoRA's own training record still describes the rest of the weights
        (out / "training.json").write_text(source.read_text())
    summary = {"config": asdict(cfg), "seconds": round(time.perf_counter() - t0, 1), **fit}
    (out / "head_fit.json").write_text(json.dumps(summary, indent=2) + "\n")
    if cfg.rows_from == "episodes":
        print(f"act-head: ({summary['seconds']} s) -> {out}", flush=True)
        return summary
    print(f"act-head: {fit['rows']} rows of {fit['instructions']} instructions, standardised error "
          f"{fit['error_before']:.4f} -> {fit['error_after']:.4f}"
          + (f", block choice agreement {fit['choice_agreement_before']:.3f} -> {fit['choice_agreement_after']:.3f}"
             if "choice_agreement_after" in fit else "") + f" ({summary['seconds']} s) -> {out}", flush=True)
    return summary


def register_commands(train_subparsers) -> None:
    import argparse

    d = RefitActHeadConfig.__dataclass_fields__
    p = train_subparsers.add_parser("act-head", help="refit only the z_ACT head of a trained LCB planner "
                                    "(lcb_ros/training/refit_act_head.py)",
                                    formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--planner", required=True, help="trained LCB planner directory")
    p.add_argument("--data", nargs="+", default=[], help="dataset directories (lcb data generate --out); "
                   "needed with --rows-from conversations")
    p.add_argument("--out", required=True, help="output planner directory")
    p.add_argument("--policy", default="", help="policy checkpoint ('' = the shipped default)")
    p.add_argument("--rows-from", choices=("conversations", "episodes"), default=d["rows_from"].default,
                   help="the <ACT> states: training conversations from --data (ridge solve + refinement), or "
                        "the first frames of simulator episodes asked as lcb eval asks (the head is refined)")
    p.add_argument("--families", default="lt5", help="--rows-from episodes: comma list of families, or lt5")
    p.add_argument("--episodes", type=int, default=d["episodes"].default, help="--rows-from episodes: per family")
    p.add_argument("--episode-seed", type=int, default=d["episode_seed"].default,
                   help="--rows-from episodes: lcb eval's base seed for the boards; not a seed you evaluate on")
    p.add_argument("--planner-mode", choices=("short", "full"), default=d["planner_mode"].default,
                   help="--rows-from episodes: the planner mode the states are read in, as lcb eval --planner-mode")
    p.add_argument("--no-progress", action="store_true", help="--rows-from episodes: no tqdm bar")
    p.add_argument("--paraphrase-share", type=float, default=d["paraphrase_share"].default,
                   help="--rows-from episodes: share of episodes asked with a training paraphrase "
                        "(lcb_ros/data/paraphrases_train.json) instead of the simulator's instruction")
    for arg in ("rows", "batch_size", "seed", "threads", "replan_every"):
        p.add_argument("--" + arg.replace("_", "-"), type=int, default=d[arg].default)
    for arg in ("slot_weight", "explain_first_prob", "short_prob"):
        p.add_argument("--" + arg.replace("_", "-"), type=float, default=d[arg].default)
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    refit_act_head(RefitActHeadConfig(
        planner=args.planner, data=tuple(args.data), out=args.out, policy=args.policy, rows=args.rows,
        slot_weight=args.slot_weight, batch_size=args.batch_size, explain_first_prob=args.explain_first_prob,
        short_prob=args.short_prob, replan_every=args.replan_every, seed=args.seed, threads=args.threads,
        rows_from=args.rows_from, families=_families(args.families), episodes=args.episodes,
        episode_seed=args.episode_seed, planner_mode=args.planner_mode, progress=not args.no_progress,
        paraphrase_share=args.paraphrase_share))
    return 0


def _families(text: str) -> tuple[str, ...]:
    from sim_bridge.constants import LT5

    names = [f.strip() for f in text.split(",") if f.strip()]
    return tuple(f for name in names for f in (LT5 if name == "lt5" else (name,)))
