"""`lcb train adapt-policy`: the policy's half of LCB's joint phase, against a frozen planner.

Why: the policy reads its latent through linear layers (FiLM, the block-slot choice, latent_proj),
and z_ACT reaches the text embedding of its instruction only to a cosine of about 0.99, which is
also the cosine between two instructions that differ in one block. Through the text-trained policy,
z_ACT picks another block than the instruction's on the first frame of 12-22 % of the relational
episodes (block to block, block next to block); that is most of LCB's gap to oracle language. Here
the frozen planner's own z_ACT for demonstration frames, planned every `replan_every` steps as at
run time, replaces the text latent on a share of the rows (`planner_share`), so the perception part
learns to read z_ACT as this planner writes it. The other rows keep the text latent, so the
oracle-language path stays trained. The action head (the state-only controller of
`lcb train controller`) and the normalisation stats are frozen, and the planner is not changed.

    lcb train adapt-policy --policy lcb_ros/checkpoints/default/policy --data DATA/clean DATA/dart \\
        --out runs/policy_adapted --steps 2000 --seed 0

The planner's latents are cached in OUT/planner_latents.safetensors (re-used when the planner,
data and replan period are the same).
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lcb_ros.training import config_checks as checks


TRAIN_PARTS = ("readers", "all")
# The policy's parameters that read the latent (train_parts="readers").
LATENT_READERS = ("encoder.film.", "slots.select.", "latent_proj.")


@dataclass
class AdaptPolicyConfig:
    """Which policy learns to read which planner's latents, on which demonstrations, for how long."""

    policy: str = ""  # trained policy checkpoint directory
    planner: str = ""  # LCB planner directory ('' = the shipped default)
    data: tuple[str, ...] = ()  # dataset directories (lcb data generate) of the families to adapt on
    out: str = ""  # output directory: a loadable policy
    steps: int = 2_000  # optimiser steps
    batch_size: int = 64  # rows per step
    planner_share: float = 0.5  # fraction of each batch conditioned on z_ACT (the rest: text latents)
    # What trains: "readers" = the layers z enters the policy through (FiLM, the block-slot choice,
    # latent_proj), so the image features stay as trained; "all" = every weight but the action head.
    train_parts: str = "readers"
    replan_every: int = 40  # demonstration steps between plans (the runtime's LLM update period)
    lr: float = 2e-4  # peak learning rate (fine-tuning a trained policy)
    weight_decay: float = 1e-4  # AdamW weight decay
    warmup_steps: int = 100  # linear warm-up before cosine decay to 5 % of lr
    grad_clip: float = 1.0  # max gradient norm
    seed: int = 0  # torch / numpy seed
    threads: int = 2  # torch intra-op threads
    log_every: int = 100  # steps between log lines (train_log.jsonl)
    eval_episodes: int = 0  # oracle-language episodes per family after training (0 = none)
    eval_seed: int = 1_000_000  # first evaluation seed (held out from the data seeds)

    def __post_init__(self):
        self.data = tuple(self.data)
        checks.checkpoint_dir("policy", self.policy)
        checks.checkpoint_dir("planner", self.planner, required=False)
        checks.dataset_dirs(self.data)
        checks.output_dir(self.out, self.policy, "policy")
        checks.positive(self, "steps", "batch_size", "replan_every", "threads", "log_every")
        if self.train_parts not in TRAIN_PARTS:
            raise ValueError(f"train_parts must be one of {TRAIN_PARTS}, got {self.train_parts!r}")
        if not 0.0 < self.planner_share <= 1.0:
            raise ValueError(f"planner_share must be in (0, 1], got {self.planner_share!r}")
        if self.warmup_steps < 0 or self.eval_episodes < 0:
            raise ValueError(f"warmup_steps and eval_episodes must be >= 0, got "
                             f"{self.warmup_steps!r}, {self.eval_episodes!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr!r}")


def planner_latents(planner, steps_ds, replan_every: int, progress: bool = True):
    """(N, latent_dim) float32: for every step row, z_ACT planned from its episode's frame at the last
    multiple of replan_every, with the conversation the runtime builds (chat_data.request_message,
    the previous reply as context). Rows whose plan gave no <ACT> are NaN."""
    from tqdm import tqdm

    from lcb_ros.chat_data import request_message

    out = np.full((len(steps_ds), planner.latent_dim), np.nan, np.float32)
    for j, ep in enumerate(tqdm(steps_ds._eps, desc="planner latents", mininterval=5, disable=not progress)):
        start, length, previous = int(steps_ds._start[j]), len(ep.actions), None
        for t in range(0, length, replan_every):
            content = request_message(ep.family, ep.instruction, previous,
                                      sort_previous_step=planner.config.sort_previous_step)
            result = planner.plan(np.asarray(ep.rgb[t]), [{"role": "user", "content": content}], mode="short")
            previous = result.text
            if result.z_act is not None:
                out[start + t:start + min(t + replan_every, length)] = result.z_act
    return out


def _cached_latents(path: Path, key: dict, compute):
    import torch
    from safetensors.torch import load_file, save_file

    meta_path = path.with_suffix(".json")
    if path.exists() and meta_path.exists() and json.loads(meta_path.read_text()) == key:
        return load_file(path)["latents"].numpy()
    latents = compute()
    save_file({"latents": torch.from_numpy(latents)}, path)
    path.with_suffix(".json").write_text(json.dumps(key, indent=2) + "\n")
    return latents


def adapt_policy(cfg: AdaptPolicyConfig, planner=None) -> dict:
    """Run the adaptation; `planner` (anything with .plan() and .latent_dim like lcb_ros.planner.Planner)
    replaces loading cfg.planner."""
    import torch
    from tqdm import tqdm

    from lcb_ros.planner import Planner
    from lcb_ros.policy import PolicyModel
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from lcb_ros.training.train_policy import lr_at, optimizer_step
    from sim_bridge.dataset import EpisodeDataset

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = PolicyModel.from_pretrained(cfg.policy)
    encoder = TextEncoder.load()
    if encoder.dim != model.config.latent_dim:
        raise ValueError(f"policy {cfg.policy!r} takes {model.config.latent_dim}-d latents, the text encoder gives {encoder.dim}")
    episodes = []
    for d in cfg.data:
        ds = EpisodeDataset(d)
        episodes += [ds[i] for i in range(len(ds))]
    steps_ds = StepDataset(episodes, StepDatasetConfig(history_length=model.config.history_length, preload=True,
                                                       anchors=model.config.goal_memory), encoder=encoder)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "train_config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    key = {"planner": str(Path(cfg.planner).resolve()) if cfg.planner else "shipped", "data": list(cfg.data),
           "replan_every": cfg.replan_every, "rows": len(steps_ds)}
    t0 = time.perf_counter()

    def plan_all():   # the LLM is loaded only when the cache cannot answer
        p = planner or Planner.from_pretrained(cfg.planner or None)
        if p.latent_dim != model.config.latent_dim:
            raise ValueError(f"planner z_ACT has {p.latent_dim} values, the policy takes {model.config.latent_dim}")
        return planner_latents(p, steps_ds, cfg.replan_every)
    z_act = torch.from_numpy(_cached_latents(out / "planner_latents.safetensors", key, plan_all))
    planned = torch.isfinite(z_act).all(1).nonzero()[:, 0].numpy()   # rows with a z_ACT
    if not len(planned):
        raise ValueError("the planner emitted no <ACT> on any demonstration frame: nothing to adapt to")
    latent_seconds = time.perf_counter() - t0

    trainable = [p for name, p in model.named_parameters() if not name.startswith("head.") and
                 (cfg.train_parts == "all" or name.startswith(LATENT_READERS))]
    model.requires_grad_(False)
    for p in trainable:
        p.requires_grad_(True)
    optimizer = torch.optim.AdamW(trainable, lr=cfg.lr, weight_decay=cfg.weight_decay)
    n_planned = max(1, round(cfg.planner_share * cfg.batch_size))
    print(f"adapt-policy: {sum(p.numel() for p in trainable):,} parameters ({cfg.train_parts}) of "
          f"{cfg.policy}; {len(steps_ds):,} steps, {len(planned):,} with z_ACT ({latent_seconds:.0f} s); "
          f"{n_planned} of {cfg.batch_size} rows per batch on z_ACT", flush=True)

    log = open(out / "train_log.jsonl", "w")
    t0 = time.perf_counter()
    model.train()
    logs: dict = {}
    for step in tqdm(range(cfg.steps), desc="adapt-policy", mininterval=5):
        lr = lr_at(step, cfg)
        rows = np.concatenate([planned[rng.integers(0, len(planned), n_planned)],
                               rng.integers(0, len(steps_ds), cfg.batch_size - n_planned)])
        batch = steps_ds.get_batch(rows)
        batch["latent"][:n_planned] = z_act[rows[:n_planned]]                  # (n_planned, D) z_ACT rows
        logs = optimizer_step(model, optimizer, batch, lr, cfg.grad_clip)
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            log.write(json.dumps({"step": step + 1, "lr": lr, "seconds": round(time.perf_counter() - t0, 1),
                                  **logs}) + "\n")
            log.flush()
    log.close()
    model.eval()
    model.config.notes = dict(model.config.notes, adapted={
        "from": str(cfg.policy), "planner": cfg.planner or "shipped", "data": list(cfg.data), "steps": cfg.steps,
        "batch_size": cfg.batch_size, "planner_share": cfg.planner_share, "train_parts": cfg.train_parts, "replan_every": cfg.replan_every,
        "lr": cfg.lr, "seed": cfg.seed})
    model.save_pretrained(out)
    summary = {"steps": cfg.steps, "rows": len(steps_ds), "planned_rows": int(len(planned)),
               "latent_seconds": round(latent_seconds, 1), "train_seconds": round(time.perf_counter() - t0, 1),
               "final": logs}
    if cfg.eval_episodes:
        from lcb_ros.training.train_controller import _evaluate
        summary["eval"] = _evaluate(model, cfg)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"done: {cfg.steps} steps in {summary['train_seconds']} s -> {out}", flush=True)
    return summary
