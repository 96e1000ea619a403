"""`lcb train panda-policy`: behaviour cloning of the 7-DoF policy π_θ(o_t, z = TextEncoder(instruction)).

The pushing recipe (train_policy.py: AdamW, warm-up + cosine over a step or wall-time budget,
safetensors checkpoints and optimiser state) on Panda demonstrations (`lcb data generate --robot
panda`). Frames are preloaded already reduced to the policy's input sizes (an integer box-average
of the stored frames, the filter the runner applies through resize_rgb), so one batch is one gather
and 25 k steps fit in ≈ 330 MB.

    lcb train panda-policy --data /work/data/panda --out runs/panda_policy --steps 4000 --max-minutes 15
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lcb_ros.training.train_policy import BCRunConfig


@dataclass
class TrainPandaPolicyConfig(BCRunConfig):
    """One behaviour-cloning run of the Panda policy (BCRunConfig; `policy` holds PandaPolicyConfig
    overrides)."""

    steps: int = 4000
    warmup_steps: int = 200
    log_every: int = 100
    save_every: int = 1000
    tasks: tuple[str, ...] = ()  # restrict to these task names (empty = every task in the data)

    def __post_init__(self):
        super().__post_init__()
        self.tasks = tuple(self.tasks)
        if not self.data:
            raise ValueError(f"give at least one dataset directory, got {self.data!r}")


def reduce_frames(frames: np.ndarray, size: int) -> np.ndarray:
    """(T, s, s, 3) uint8 -> (T, size, size, 3) uint8: box-average when s is a multiple of size."""
    frames = np.asarray(frames)
    s = frames.shape[1]
    if s == size:
        return frames
    if s % size:
        from lcb_ros.image_ops import resize_rgb
        return np.stack([resize_rgb(np.asarray(f), size, size) for f in frames])
    k = s // size
    blocks = np.asarray(frames, np.float32).reshape(len(frames), size, k, size, k, 3)
    return np.round(blocks.mean(axis=(2, 4))).astype(np.uint8)


class PandaStepData:
    """Every step of the kept episodes in RAM, as tensors; `get_batch(rows)` is one gather per field."""

    def __init__(self, episodes, static_size: int, gripper_size: int, encoder, with_target: bool = False,
                 with_waypoint: bool = False, action_chunk: int = 1):
        import torch

        if not episodes:
            raise ValueError("no successful panda episodes in the given datasets")
        self.target = self._optional(episodes, "target", "the policy reads the commanded target (target_input)") \
            if with_target else None
        self.waypoint = self._optional(episodes, "waypoint", "the policy predicts waypoints (waypoint_head)") \
            if with_waypoint else None
        self.static = torch.from_numpy(np.concatenate([reduce_frames(e.rgb_static, static_size) for e in episodes]))
        self.gripper = torch.from_numpy(np.concatenate([reduce_frames(e.rgb_gripper, gripper_size) for e in episodes]))
        self.proprio = torch.from_numpy(np.concatenate([np.asarray(e.proprio, np.float32) for e in episodes]))
        self.actions = torch.from_numpy(np.concatenate([np.asarray(e.actions, np.float32) for e in episodes]))
        texts = [s for e in episodes for s in e.low_level_instructions]
        self.unique_instructions = sorted(set(texts))
        lookup = {s: i for i, s in enumerate(self.unique_instructions)}
        self.instruction_ids = torch.tensor([lookup[s] for s in texts])                # (N,)
        self.embeddings = torch.from_numpy(encoder.encode(self.unique_instructions))   # (U, D)
        from sim_bridge.panda.tasks import TASK_NAMES   # the task head's class order

        self.task_ids = torch.tensor([TASK_NAMES.index(e.family) for e in episodes for _ in range(len(e))])  # (N,)
        # each row's episode's last row: a chunk past the episode's end repeats its last action
        ends = np.cumsum([len(e) for e in episodes]) - 1
        self.last_row = torch.from_numpy(np.repeat(ends, [len(e) for e in episodes]))  # (N,)
        self.action_chunk = action_chunk
        self.episodes = len(episodes)

    @staticmethod
    def _optional(episodes, name: str, why: str):
        import torch

        missing = [f"{e.family}/ep_{e.seed:06d}" for e in episodes if getattr(e, name) is None]
        if missing:
            raise ValueError(f"{why}, but {len(missing)} episodes have no {name}.npy (recorded before it "
                             f"was), e.g. {missing[0]!r}: regenerate them with `lcb data generate --robot panda`")
        return torch.from_numpy(np.concatenate([np.asarray(getattr(e, name), np.float32) for e in episodes]))

    def __len__(self) -> int:
        return len(self.actions)

    def get_batch(self, rows) -> dict:
        import torch

        r = torch.as_tensor(np.asarray(rows, np.int64))
        batch = {"rgb_static": self.static[r], "rgb_gripper": self.gripper[r],  # (B, S, S, 3), (B, G, G, 3)
                 "proprio": self.proprio[r], "action": self.actions[r],        # (B, 15), (B, 7)
                 "latent": self.embeddings[self.instruction_ids[r]],           # (B, D)
                 "task": self.task_ids[r]}                                     # (B,)
        if self.action_chunk > 1:
            ahead = torch.minimum(r[:, None] + torch.arange(self.action_chunk), self.last_row[r][:, None])  # (B, k)
            batch["action_chunk"] = self.actions[ahead]                        # (B, k, 7)
        if self.target is not None:
            batch["target"] = self.target[r]                                   # (B, 6)
        if self.waypoint is not None:
            batch["waypoint"] = self.waypoint[r]                               # (B, 4)
        return batch

    def compute_stats(self) -> dict:
        from lcb_ros.policy.modeling_panda_policy import target_offset

        emb = self.embeddings                                                  # (U, D)
        std = emb.std(0) if len(emb) > 1 else emb.new_ones(emb.shape[1])
        stats = {}
        if self.target is not None:
            offset = target_offset(self.target, self.proprio)                  # (N, 6)
            # Floor: 5 mm / 0.005 rad. Roll and pitch barely lag in the data; a tiny std would turn
            # a blocked arm's offset into hundreds of standard deviations.
            stats = {"target_offset_mean": offset.mean(0), "target_offset_std": offset.std(0).clamp(min=0.005)}
        if self.waypoint is not None:
            stats.update(waypoint_mean=self.waypoint.mean(0), waypoint_std=self.waypoint.std(0).clamp(min=0.01))
        return {**stats, "action_mean": self.actions[:, :6].mean(0), "action_std": self.actions[:, :6].std(0),
                "proprio_mean": self.proprio.mean(0), "proprio_std": self.proprio.std(0),
                "latent_mean": emb.mean(0), "latent_std": std.clamp(min=0.1 * float(std.median()) + 1e-6)}


def train_panda_policy(cfg: TrainPandaPolicyConfig) -> dict:
    import torch
    from tqdm import tqdm

    from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
    from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.train_policy import (budget_fraction, lr_at, optimizer_and_start, optimizer_step,
                                               save_train_state, time_is_up)
    from sim_bridge.panda.dataset import PandaEpisodeDataset

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    encoder = TextEncoder.load()
    episodes = []
    for d in cfg.data:
        ds = PandaEpisodeDataset(d, tasks=cfg.tasks or None)
        episodes += [ds[i] for i in range(len(ds))]
    policy_cfg = PandaPolicyConfig(latent_dim=encoder.dim, notes={"data": list(cfg.data), "seed": cfg.seed,
                                                                  "steps": cfg.steps}, **cfg.policy)
    data = PandaStepData(episodes, policy_cfg.static_size, policy_cfg.gripper_size, encoder,
                         with_target=policy_cfg.target_input, with_waypoint=policy_cfg.waypoint_head,
                         action_chunk=policy_cfg.action_chunk)
    model = PandaPolicyModel(policy_cfg)
    model.set_normalization(data.compute_stats())
    model, optimizer, start, rng = optimizer_and_start(model, cfg, out, rng)
    (out / "train_config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    print(f"panda policy: {model.num_parameters():,} parameters; {len(data):,} steps from {data.episodes} "
          f"episodes, {len(data.unique_instructions)} instructions", flush=True)
    log = open(out / "train_log.jsonl", "a" if start else "w")   # a fresh run does not add to an old log
    t0 = time.perf_counter()
    model.train()
    step, logs = start, {}
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc="panda policy", mininterval=5)
    for step in bar:
        fraction = budget_fraction(step, time.perf_counter() - t0, cfg)
        batch = data.get_batch(rng.integers(0, len(data), cfg.batch_size))
        logs = optimizer_step(model, optimizer, batch, lr_at(step, cfg, fraction), cfg.grad_clip)
        done = time_is_up(step, time.perf_counter() - t0, cfg)
        if (step + 1) % cfg.log_every == 0 or done:
            log.write(json.dumps({"step": step + 1, "lr": lr_at(step, cfg, fraction),
                                  "seconds": round(time.perf_counter() - t0, 1), **logs}) + "\n")
            log.flush()
            bar.set_postfix(mse=f"{logs['mse']:.3f}", grip=f"{logs['gripper_acc']:.3f}")
        if (step + 1) % cfg.save_every == 0 or done:
            model.save_pretrained(out)
            save_train_state(out / "train_state", optimizer, step + 1, {"seed": cfg.seed})
        if done:
            break
    log.close()
    minutes = (time.perf_counter() - t0) / 60
    summary = {"steps": step + 1, "minutes": round(minutes, 2), "final": logs, "train_steps": len(data),
               "episodes": data.episodes}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"done: {step + 1} steps in {minutes:.1f} min -> {out}", flush=True)
    return summary


def cmd_train_panda_policy(args) -> int:
    from lcb_ros.cli_models import _overrides

    cfg = TrainPandaPolicyConfig(
        data=tuple(args.data), out=args.out, tasks=tuple(t for t in args.tasks.split(",") if t),
        steps=args.steps, batch_size=args.batch_size, lr=args.lr, weight_decay=args.weight_decay,
        warmup_steps=args.warmup_steps, seed=args.seed, threads=args.threads, log_every=args.log_every,
        save_every=args.save_every, max_minutes=args.max_minutes, resume=args.resume,
        policy=_overrides(args.set))
    train_panda_policy(cfg)
    return 0


def register_commands(train) -> None:
    """Add `lcb train panda-policy` to the `train` group's subparsers (imports nothing heavy)."""
    import argparse

    p = train.add_parser("panda-policy", help="behaviour-clone the 7-DoF Panda policy on panda demonstrations",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, help="panda dataset directories")
    p.add_argument("--out", required=True, help="output checkpoint directory")
    p.add_argument("--tasks", default="", help="comma list of task names (default: all in the data)")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--warmup-steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--log-every", type=int, default=100)
    p.add_argument("--save-every", type=int, default=1000)
    p.add_argument("--max-minutes", type=float, default=0.0, help="wall-time limit (0 = none)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/train_state")
    p.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="PandaPolicyConfig overrides, e.g. hidden_dim=128")
    p.set_defaults(func=cmd_train_panda_policy)
