"""`lcb train controller`: refit the goal-conditioned action head of a trained policy on state alone.

Why a separate stage: with action_head_input="goal" and goal_teacher_forcing=1 the action head never
sees the image. Its input is proprioception plus the expert's block and goal points, so its fit does
not depend on the image encoder. Inside `lcb train policy` it still shares each batch of 64 with the
encoder, and the shipped 14k-step run gave it 0.9 M samples. Here no frame is read, so batches of
512 cost milliseconds, and 5k steps take about 20 s on two cores. Only the `head.*` weights change;
the encoder, the goal head and the normalisation stats are copied unchanged, so the latent space the
planner was trained against stays the same. The shipped policy's card gives the measured effect.

    lcb train controller --policy runs/policy --data /work/data/lt5p/clean /work/data/lt5p/dart \\
        --out runs/policy_refit --steps 5000 --batch-size 512 --seed 0
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lcb_ros.training import config_checks as checks


@dataclass
class TrainControllerConfig:
    """Which policy's head is refit, on which demonstrations, for how long."""

    policy: str = ""  # trained policy checkpoint directory (action_head_input="goal")
    data: tuple[str, ...] = ()  # dataset directories with the experts' goal points (lcb data generate)
    out: str = ""  # output directory: a loadable policy, the input one with the refit head
    steps: int = 5_000  # optimiser steps
    batch_size: int = 512  # samples per step (state only: large batches are cheap)
    lr: float = 1e-3  # peak learning rate
    weight_decay: float = 1e-4  # AdamW weight decay
    warmup_steps: int = 200  # linear warm-up before cosine decay to 5 % of lr
    grad_clip: float = 1.0  # max gradient norm
    reinit: bool = False  # start the head from fresh weights instead of the trained ones
    # Gaussian noise (metres) on the expert's points fed to the head, or None for the policy's own
    # goal_input_noise_m. At run time the head reads the goal head's points, which are off by about
    # a centimetre; a head fit on exact points alone can depend on them more sharply than that allows.
    goal_noise_m: float | None = None
    seed: int = 0  # torch / numpy seed
    threads: int = 2  # torch intra-op threads
    log_every: int = 500  # steps between log lines (train_log.jsonl)
    eval_episodes: int = 0  # oracle-language episodes per family after the fit (0 = none)
    eval_seed: int = 1_000_000  # first evaluation seed (held out from the data seeds)

    def __post_init__(self):
        self.data = tuple(self.data)
        checks.checkpoint_dir("policy", self.policy)
        checks.dataset_dirs(self.data)
        checks.output_dir(self.out, self.policy, "policy")
        checks.positive(self, "steps", "batch_size", "threads", "log_every")
        if self.warmup_steps < 0 or self.eval_episodes < 0:
            raise ValueError(f"warmup_steps and eval_episodes must be >= 0, got "
                             f"{self.warmup_steps!r}, {self.eval_episodes!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr!r}")
        if self.goal_noise_m is not None and not self.goal_noise_m >= 0:
            raise ValueError(f"goal_noise_m must be >= 0 (metres) or None, got {self.goal_noise_m!r}")


def goal_rows(steps_ds) -> np.ndarray:
    """Flat step indices whose expert goal points are known (the rows the head can be fit on)."""
    import torch

    if steps_ds.goal_xy is None:
        raise ValueError("the datasets carry no expert goal points (goal_xy): regenerate them with lcb data generate")
    rows = torch.isfinite(steps_ds.goal_xy).all(1).nonzero()[:, 0].numpy()
    if not len(rows):
        raise ValueError("no step of the datasets has known expert goal points")
    return rows


def train_controller(cfg: TrainControllerConfig) -> dict:
    import torch
    from tqdm import tqdm

    from lcb_ros.policy import PolicyModel
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from lcb_ros.training.train_policy import lr_at
    from sim_bridge.dataset import EpisodeDataset

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = PolicyModel.from_pretrained(cfg.policy)
    if model.config.action_head_input != "goal":
        raise ValueError(f"policy {cfg.policy!r} has action_head_input={model.config.action_head_input!r}; "
                         f"only a goal-conditioned head ('goal') can be refit on state alone")
    if cfg.goal_noise_m is not None:   # saved with the refit policy, so its config says how it was fit
        model.config.goal_input_noise_m = float(cfg.goal_noise_m)
    episodes = []
    for d in cfg.data:
        ds = EpisodeDataset(d)
        episodes += [ds[i] for i in range(len(ds))]
    steps_ds = StepDataset(episodes, StepDatasetConfig(history_length=model.config.history_length))
    rows = goal_rows(steps_ds)
    if cfg.reinit:
        for layer in model.head:
            if hasattr(layer, "reset_parameters"):
                layer.reset_parameters()
    model.requires_grad_(False)
    model.head.requires_grad_(True)
    optimizer = torch.optim.AdamW(model.head.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    print(f"controller: refitting {sum(p.numel() for p in model.head.parameters()):,} head parameters of "
          f"{cfg.policy} on {len(rows):,} steps", flush=True)

    log = open(out / "train_log.jsonl", "w")
    t0 = time.perf_counter()
    model.train()
    logs: dict = {}
    for step in tqdm(range(cfg.steps), desc="controller", mininterval=5):
        lr = lr_at(step, cfg)
        for g in optimizer.param_groups:
            g["lr"] = lr
        loss, logs = model.controller_forward(steps_ds.get_state_batch(rows[rng.integers(0, len(rows), cfg.batch_size)]))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.head.parameters(), cfg.grad_clip)
        optimizer.step()
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            log.write(json.dumps({"step": step + 1, "lr": lr, "seconds": round(time.perf_counter() - t0, 1), **logs}) + "\n")
            log.flush()
    log.close()
    model.eval()
    model.config.notes = dict(model.config.notes, controller={
        "from": str(cfg.policy), "data": list(cfg.data), "steps": cfg.steps, "batch_size": cfg.batch_size,
        "seed": cfg.seed, "reinit": cfg.reinit,
        "goal_noise_m": model.config.goal_input_noise_m, "final_mse": round(logs["mse"], 5)})
    model.save_pretrained(out)
    summary = {"steps": cfg.steps, "rows": int(len(rows)), "seconds": round(time.perf_counter() - t0, 1),
               "final_mse": logs["mse"]}
    if cfg.eval_episodes:
        summary["eval"] = _evaluate(model, cfg)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"done: {cfg.steps} steps in {summary['seconds']} s, final mse {logs['mse']:.4f} -> {out}", flush=True)
    return summary


def _evaluate(model, cfg: TrainControllerConfig) -> dict:
    from lcb_ros.policy import PolicyRunner, PolicyRunnerConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.policy_eval import PolicyEvalConfig, evaluate_policy

    res = evaluate_policy(PolicyRunner(model, PolicyRunnerConfig(num_threads=0)), TextEncoder.load(),
                          PolicyEvalConfig(episodes=cfg.eval_episodes, seed=cfg.eval_seed))
    print(f"eval: mean {res['mean_success']:.3f} " +
          " ".join(f"{k}={v:.2f}" for k, v in res["per_family"].items()), flush=True)
    return {k: v for k, v in res.items() if k != "episodes"}
