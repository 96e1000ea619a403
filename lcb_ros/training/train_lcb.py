"""`lcb train lcb` (LCB planner) and `lcb train language-planner` (the paper's baseline).

Cold start: the z_ACT head is first fitted in closed form (ridge, training/head_fit.py); then the
policy is frozen and LoRA + the <ACT> row + projector + vision encoder + z_ACT head train on
L = λ1·L_policy + λ2·L_LM + λ3·L_CLIP + λ4·L_align (L_align: this project's addition, λ4 = 0 gives
the paper's loss). An optional joint phase (--joint-steps) then
unfreezes the policy. Any λ may be 0 (ablations); every term is logged. The language planner is the
same model and data with replies that are the low-level instruction as text, trained on L_LM only.

Robots: `--robot pushing` (the default: PolicyModel, sim_bridge datasets) or `--robot panda`
(PandaPolicyModel, `lcb data generate --robot panda` datasets, the planner on the square static
camera; training/lcb_batches.py's RobotLayout holds every difference).

Ctrl-C or SIGTERM (a closed session) stops a single-process run after the step in flight, saved
whatever --save-every says; the command exits with 128 + the signal's number, and the same command
with --resume goes on from that step (a second signal stops at once, unsaved).

Multi-GPU / multi-process: launch with torchrun; each rank samples its own batches and DDP averages
the gradients (gloo on CPU, nccl on CUDA). Rank 0 logs and saves.

Output directory:
  planner/          LCBPlanner.save_pretrained (what Planner.from_pretrained loads)
  policy/           the policy after the joint phase (only with --joint-steps > 0)
  train_state/      optimizer.safetensors + state.json (resume with --resume)
  log.jsonl         one line per logged step: every loss term, z_ACT retrieval top-1, s/step
"""
from __future__ import annotations

import json
import math
import signal
from dataclasses import dataclass, field
from pathlib import Path

ROBOTS = ("pushing", "panda")
# Side of the Panda planner's square image: the stored static frames (100 px = resize_rgb of the
# 200 px render), so training sees exactly what Planner.plan's resize_rgb makes of a rendered frame.
PANDA_PLANNER_IMAGE = 100
# The z_ACT head's default learning rate when it starts trained (TrainLCBConfig.lr_act_head): the
# scale head_fit.refine_for_policy steps a ridge solution at.
TRAINED_HEAD_LR = 1e-5


@dataclass
class TrainLCBConfig:
    """One training run of the planner."""

    data: tuple = ()
    """Dataset directories (lcb data generate --out)."""
    out: str = "runs/lcb"
    """Output directory (see module doc)."""
    policy: str | None = None
    """Policy checkpoint directory (None = the shipped lcb_ros/checkpoints/default/policy, for robot
    'panda' lcb_ros/checkpoints/panda/policy; 'none' = no policy, only with lambda_policy = 0 and no
    joint phase)."""
    interface: str = "act"
    """'act' = LCB, 'language' = the language-planner baseline."""
    robot: str = "pushing"
    """'pushing' (PolicyModel, sim_bridge datasets) or 'panda' (the 7-DoF PandaPolicyModel, Panda
    datasets; the planner sees the static camera at PANDA_PLANNER_IMAGE px square unless `planner`
    sets another square size, and the default policy is lcb_ros/checkpoints/panda/policy)."""
    planner: dict = field(default_factory=dict)
    """PlannerConfig overrides (e.g. {"llm": "/path/to/hf_dir", "lora_r": 16})."""
    init: str | None = None
    """Start from this planner checkpoint instead of a fresh LoRA (e.g. for a joint phase)."""
    steps: int = 500
    """Cold-start steps (policy frozen)."""
    joint_steps: int = 0
    """Joint steps after the cold start (policy unfrozen)."""
    batch_size: int = 8
    """Samples per step per process."""
    lr: float = 3e-4
    """Peak learning rate of LoRA and the <ACT> row."""
    lr_act_row: float = 1e-2
    """Peak learning rate of the <ACT> embedding row (one row: it needs a larger step than LoRA to
    make <ACT> win the greedy argmax within a few hundred steps)."""
    lr_vision: float = 1e-3
    """Peak learning rate of the vision encoder and projector (and of the z_ACT head, see lr_act_head)."""
    lr_act_head: float | None = None
    """Peak learning rate of the z_ACT head. None: 1e-5 when the head starts from trained weights
    (head_init 'ridge', or an --init planner), else lr_vision. Why: a ridge-fit head has weights of
    ~1e-3 or less, and Adam moves every weight by about lr per step, so lr_vision undid the fit
    within a few steps (runs from refit planners logged policy losses of 10-33 by step 10;
    docs/architecture.md)."""
    lr_policy: float = 1e-4
    """Learning rate of the policy in the joint phase."""
    warmup_steps: int = 20
    """Linear warm-up, then cosine decay to 10 % over all steps."""
    lambda_policy: float = 1.0
    """λ1: behaviour cloning through the policy with z_ACT."""
    lambda_lm: float = 1.0
    """λ2: next-token loss on the assistant reply."""
    lambda_clip: float = 1.0
    """λ3: contrastive z_ACT <-> text embedding of the ground-truth instruction."""
    head_init: str = "ridge"
    """'ridge': before the first step, set the z_ACT head to the least-squares map from the current
    `<ACT>` states onto the instructions' text embeddings (training/head_fit.py; 'act' interface,
    not on resume); 'none': keep the head as built or loaded."""
    head_refit: bool = True
    """Fit the z_ACT head in closed form again after the last step ('act' interface, as head_init):
    gradient steps move the `<ACT>` states faster than the head follows (measured: standardised
    error 0.65 with the trained head, 0.06 after the refit, same states)."""
    head_init_rows: int = 1024
    """Actionable samples each ridge fit (head_init, head_refit) uses."""
    head_slot_weight: float = 1.0
    """Weight of the policy's block choice in each head fit: after the ridge solve, gradient steps on
    the standardised error + this x KL(the policy's block-slot choice on g_txt || on z_ACT)
    (head_fit.refine_for_policy; policies with block slots). 0 = the plain ridge solve."""
    lambda_align: float = 1.0
    """λ4 (this project's addition, 0 = the paper's three terms): MSE between z_ACT and g_txt in the
    policy's standardised latent space (losses.alignment_loss)."""
    clip_temperature: float = 0.07
    """Temperature of the CLIP logits."""
    replay_prob: float = 0.25
    """Share of samples that are replay (base-model answers to general prompts); 0 = no replay."""
    replay_file: str | None = None
    """JSON {"short"|"full": {prompt: answer}} to replay instead of generating the base model's
    answers (e.g. answers of a larger model); None = generate once and cache."""
    explain_first_prob: float = 0.2
    """Share of actionable samples in the explain-first form."""
    short_prob: float = 0.5
    """Share of the other actionable samples in short style."""
    scene_question_prob: float = 0.0
    """Share of samples replaced by a question about the frame's block positions
    (chat_data.scene_question_sample; pushing data)."""
    partner_question_prob: float = 0.0
    """Share of samples replaced by a question about which block shares a colour or shape with
    another (chat_data.partner_question_sample; pushing data)."""
    reasoning_hops: int = 1
    """1 or 2: the hops a detailed reasoning answer states before the step (ChatDataConfig)."""
    replan_every: int = 40
    """Steps between the re-plans long-horizon samples are asked as (ChatDataConfig.replan_every):
    the LLM update period the planner will run at."""
    shuffle_partners: bool = False
    """Random partner order in the scene text's clauses (ChatDataConfig.shuffle_partners; needs
    the planner's scene_partners)."""
    grad_clip: float = 1.0
    """Max global gradient norm."""
    activation_checkpointing: bool = False
    """Recompute each decoder layer's activations in the backward pass instead of keeping them:
    the same gradients, far less memory, more time per step (benchmarks/planner_checkpointing.py
    measures both on one batch)."""
    seed: int = 0
    """Seed of initialisation and batch sampling."""
    threads: int = 2
    """torch CPU threads per process."""
    bf16: str = "auto"
    """'auto' (bf16 base weights + autocast when the CPU/GPU supports bf16), 'on' or 'off'."""
    device: str = "auto"
    """'auto' (CUDA when present), 'cpu' or 'cuda'."""
    log_every: int = 10
    """Steps between log lines."""
    save_every: int = 100
    """Steps between checkpoints (and at the end)."""
    max_minutes: float = 0.0
    """Stop (and save) after this much wall time, counted over resumes; 0 = no limit. The
    learning-rate schedule then anneals over whichever budget, steps or minutes, runs out first."""
    resume: bool = False
    """Continue from OUT/train_state."""
    progress: bool = True
    """Show a tqdm bar."""

    def __post_init__(self):
        self.data = tuple(self.data)
        if not self.data:
            raise ValueError("data must name at least one dataset directory, got ()")
        if self.interface not in ("act", "language"):
            raise ValueError(f"interface must be 'act' or 'language', got {self.interface!r}")
        if self.robot not in ROBOTS:
            raise ValueError(f"robot must be 'pushing' or 'panda', got {self.robot!r}")
        if self.robot == "panda":   # Planner.plan refuses frames of another aspect ratio than its own
            w = self.planner.get("image_width", PANDA_PLANNER_IMAGE)
            h = self.planner.get("image_height", PANDA_PLANNER_IMAGE)
            if w != h:
                raise ValueError(f"robot 'panda' needs a square planner image (the static camera is square), "
                                 f"got {w}x{h}")
        if self.head_init not in ("ridge", "none"):
            raise ValueError(f"head_init must be 'ridge' or 'none', got {self.head_init!r}")
        for name in ("steps", "batch_size", "log_every", "save_every", "threads", "head_init_rows"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be a positive int, got {getattr(self, name)!r}")
        if self.joint_steps < 0 or self.warmup_steps < 0:
            raise ValueError(f"joint_steps and warmup_steps must be >= 0, got {self.joint_steps}, {self.warmup_steps}")
        if self.lr_act_head is not None and not self.lr_act_head > 0:
            raise ValueError(f"lr_act_head must be > 0 (or None for the default), got {self.lr_act_head!r}")
        for name in ("lambda_policy", "lambda_lm", "lambda_clip", "lambda_align", "max_minutes", "head_slot_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.lambda_policy + self.lambda_lm + self.lambda_clip + self.lambda_align == 0:
            raise ValueError("all loss weights are 0: nothing to train")
        if self.interface == "language" and (self.lambda_policy or self.lambda_clip or self.lambda_align):
            raise ValueError(f"the language planner trains on L_LM only; got lambda_policy={self.lambda_policy}, "
                             f"lambda_clip={self.lambda_clip}, lambda_align={self.lambda_align}")
        if self.policy == "none" and (self.lambda_policy or self.joint_steps):
            raise ValueError(f"policy='none' needs lambda_policy=0 and joint_steps=0, got "
                             f"{self.lambda_policy}, {self.joint_steps}")
        if self.bf16 not in ("auto", "on", "off"):
            raise ValueError(f"bf16 must be auto, on or off, got {self.bf16!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if not 0 < self.clip_temperature <= 1:
            raise ValueError(f"clip_temperature must be in (0, 1], got {self.clip_temperature!r}")
        from lcb_ros.chat_data import ChatDataConfig

        ChatDataConfig(explain_first_prob=self.explain_first_prob, short_prob=self.short_prob,   # its checks
                       scene_question_prob=self.scene_question_prob, partner_question_prob=self.partner_question_prob,
                       reasoning_hops=self.reasoning_hops, shuffle_partners=self.shuffle_partners,
                       replan_every=self.replan_every)
        if self.replay_file is not None and not Path(self.replay_file).is_file():
            raise ValueError(f"replay_file {self.replay_file!r} does not exist")
        for p in self.data:
            if not Path(p).is_dir():
                raise ValueError(f"dataset directory {p!r} does not exist")

    def act_head_lr(self) -> float:
        """lr_act_head, or its default for this run (see the field)."""
        if self.lr_act_head is not None:
            return self.lr_act_head
        return TRAINED_HEAD_LR if (self.head_init == "ridge" or self.init) else self.lr_vision


def _lr_factor(step: int, total: int, warmup: int, time_used: float = 0.0) -> float:
    """Warm-up, then cosine to 10 %; progress is the step share or `time_used` (the share of
    max_minutes spent), whichever is further, so a time-capped run still ends annealed."""
    if step < warmup:
        return (step + 1) / warmup
    progress = max((step - warmup) / max(1, total - warmup), time_used)
    return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def train_lcb(config: TrainLCBConfig) -> dict:
    """Run training; returns the last logged metrics."""
    from lcb_ros.training.lcb_loop import run

    return run(config)


def _cmd_train(args, interface: str) -> int:
    planner = json.loads(args.planner) if args.planner else {}
    cfg = TrainLCBConfig(
        data=tuple(args.data), out=args.out, policy=args.policy, interface=interface, robot=args.robot,
        planner=planner,
        init=args.init, head_init=args.head_init, head_refit=not args.no_head_refit,
        head_init_rows=args.head_init_rows, head_slot_weight=args.head_slot_weight, steps=args.steps,
        joint_steps=args.joint_steps, batch_size=args.batch_size,
        lr=args.lr, lr_act_row=args.lr_act_row, lr_vision=args.lr_vision, lr_act_head=args.lr_act_head,
        lr_policy=args.lr_policy, warmup_steps=args.warmup_steps,
        lambda_policy=args.lambda_policy if interface == "act" else 0.0, lambda_lm=args.lambda_lm,
        lambda_clip=args.lambda_clip if interface == "act" else 0.0,
        lambda_align=args.lambda_align if interface == "act" else 0.0, clip_temperature=args.clip_temperature,
        replay_prob=args.replay_prob, replay_file=args.replay_file, explain_first_prob=args.explain_first_prob, short_prob=args.short_prob,
        scene_question_prob=args.scene_question_prob, partner_question_prob=args.partner_question_prob,
        reasoning_hops=args.reasoning_hops, shuffle_partners=args.shuffle_partners, replan_every=args.replan_every,
        activation_checkpointing=args.activation_checkpointing,
        seed=args.seed, threads=args.threads, bf16=args.bf16, device=args.device, log_every=args.log_every,
        save_every=args.save_every, max_minutes=args.max_minutes, resume=args.resume,
        progress=not args.no_progress)
    metrics = train_lcb(cfg)
    print(json.dumps(metrics, indent=1))
    if metrics.get("stopped_by"):   # saved, not finished: a shell (or `lcb train recipe`) sees a stop
        return 128 + signal.Signals[metrics["stopped_by"]].value
    return 0


def register_commands(train_subparsers) -> None:
    """Add `lcb train lcb` and `lcb train language-planner` (called from lcb_ros/cli_models.py)."""
    import argparse

    d = TrainLCBConfig.__dataclass_fields__
    for name, interface, help_text in (
            ("lcb", "act", "train the LCB planner (<ACT> latent) against the frozen policy"),
            ("language-planner", "language", "train the baseline planner that replies with the instruction as text")):
        p = train_subparsers.add_parser(name, help=help_text, description=__doc__.split("\n\n")[0],
                                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        p.add_argument("--data", nargs="+", required=True, help="dataset directories")
        p.add_argument("--out", required=True, help="output directory")
        p.add_argument("--robot", choices=ROBOTS, default=d["robot"].default,
                       help="pushing: sim_bridge data + PolicyModel; panda: Panda data + PandaPolicyModel")
        p.add_argument("--policy", default=None, help="policy checkpoint (default: the shipped pushing one; "
                       "panda: lcb_ros/checkpoints/panda/policy); 'none' = no policy (no policy terms)")
        p.add_argument("--planner", default=None, help='PlannerConfig overrides as JSON, e.g. \'{"lora_r": 16}\'')
        p.add_argument("--init", default=None, help="start from this planner checkpoint")
        p.add_argument("--head-init", choices=("ridge", "none"), default=d["head_init"].default,
                       help="warm start of the z_ACT head (lcb only; see TrainLCBConfig.head_init)")
        for arg in ("steps", "joint_steps", "batch_size", "warmup_steps", "seed", "threads", "log_every",
                    "save_every", "head_init_rows", "reasoning_hops", "replan_every"):
            p.add_argument("--" + arg.replace("_", "-"), type=int, default=d[arg].default)
        for arg in ("lr", "lr_act_row", "lr_vision", "lr_policy", "lambda_policy", "lambda_lm", "lambda_clip",
                    "lambda_align", "clip_temperature", "replay_prob", "explain_first_prob", "short_prob", "scene_question_prob",
                    "partner_question_prob", "max_minutes",
                    "head_slot_weight"):
            p.add_argument("--" + arg.replace("_", "-"), type=float, default=d[arg].default)
        p.add_argument("--lr-act-head", type=float, default=None,
                       help="z_ACT head learning rate (default: 1e-5 when the head starts trained, else --lr-vision; "
                            "see TrainLCBConfig.lr_act_head)")
        p.add_argument("--replay-file", default=None, help="replay answers JSON {mode: {prompt: answer}}")
        p.add_argument("--bf16", choices=("auto", "on", "off"), default="auto")
        p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
        p.add_argument("--shuffle-partners", action="store_true",
                       help="random partner order in the scene text (TrainLCBConfig.shuffle_partners)")
        p.add_argument("--no-head-refit", action="store_true", help="keep the gradient-trained z_ACT head at the end")
        p.add_argument("--activation-checkpointing", action="store_true",
                       help="recompute the LLM's activations in the backward pass: less memory, slower steps")
        p.add_argument("--resume", action="store_true", help="continue from OUT/train_state")
        p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
        p.set_defaults(func=lambda args, i=interface: _cmd_train(args, i))
