"""`lcb train policy`: behaviour cloning of π_θ(o_t, z = TextEncoder(instruction)) on demonstrations.

Recipe (why): frames are preloaded into RAM and batches gathered in one indexing op (Python
per-item loading would cost more than the tiny network); AdamW with warm-up + cosine decay; MSE
in dataset-normalised action units; random-shift augmentation inside the model. The output
directory is a loadable policy checkpoint at every save (config.json + model.safetensors, with the
normalisation stats), and `train_state/` holds the optimiser (safetensors + JSON) for --resume.
An optional in-process evaluation (oracle instructions, see policy_eval.py) reports per-family
success and keeps the best checkpoint in `best/`.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class BCRunConfig:
    """What every behaviour-cloning run (pushing, Panda) is told: data, output, optimiser, budget."""

    data: tuple[str, ...] = ()  # dataset directories (lcb data generate [--robot panda] --out ...)
    out: str = ""  # output checkpoint directory (config.json + model.safetensors, loadable at every save)
    steps: int = 20_000  # optimiser steps
    batch_size: int = 64  # samples per step
    lr: float = 1e-3  # peak learning rate
    weight_decay: float = 1e-4  # AdamW weight decay
    warmup_steps: int = 500  # linear warm-up before cosine decay to 5 % of lr
    grad_clip: float = 1.0  # max gradient norm
    seed: int = 0  # torch / numpy seed
    threads: int = 2  # torch intra-op threads
    log_every: int = 200  # steps between log lines (train_log.jsonl)
    save_every: int = 2_000  # steps between checkpoints
    max_minutes: float = 0.0  # stop after this wall time (0 = no limit); the schedule anneals anyway
    resume: bool = False  # continue from out/train_state
    policy: dict = field(default_factory=dict)  # policy config overrides

    def __post_init__(self):
        self.data = tuple(self.data)
        for d in self.data:
            if not Path(d).is_dir():
                raise ValueError(f"dataset directory {d!r} does not exist")
        if not self.out:
            raise ValueError(f"out must be a directory path, got {self.out!r}")
        for name in ("steps", "batch_size", "threads", "log_every", "save_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {self.warmup_steps!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr!r}")
        if self.max_minutes < 0:
            raise ValueError(f"max_minutes must be >= 0, got {self.max_minutes!r}")


@dataclass
class TrainPolicyConfig(BCRunConfig):
    """One behaviour-cloning run of the pushing policy (BCRunConfig + data collection, DAgger, evaluation;
    `policy` holds PolicyConfig overrides, the image size comes from the data)."""

    collect_episodes: int = 0  # extra in-process expert episodes per family (collect.py)
    collect_noise_std: float = 0.01  # DART noise (m) on half of those episodes
    collect_seed: int = 500_000  # first seed of collected episodes (below eval_seed)
    dagger_rounds: int = 0  # DAgger rounds spread evenly over training
    dagger_episodes: int = 20  # policy-driven, expert-labelled episodes per family per round
    expert_routes: str = "named"  # expert of collected / DAgger episodes; must match the datasets'
    dagger_max_steps: int = 60  # step cap of DAgger episodes (a weak policy's 200-step failures cost
    # minutes per round on a loaded CPU, and the early states matter most)
    eval_every: int = 0  # steps between evaluations (0 = only at the end)
    eval_episodes: int = 0  # episodes per family per evaluation (0 = no evaluation)
    eval_families: tuple[str, ...] = ()  # default: the paper's five
    eval_seed: int = 1_000_000  # first evaluation seed (held out from the data seeds)
    eval_max_steps: int = 200  # step limit per evaluation episode (the benchmark uses 200)

    def __post_init__(self):
        super().__post_init__()
        if not self.data and not self.collect_episodes:
            raise ValueError("give dataset directories (data) or collect_episodes > 0, got neither")
        for name in ("eval_every", "eval_episodes", "collect_episodes", "dagger_rounds",
                     "dagger_episodes", "dagger_max_steps"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.expert_routes not in ("all", "named"):
            raise ValueError(f"expert_routes must be 'all' or 'named', got {self.expert_routes!r}")


def budget_fraction(step: int, seconds: float, cfg: TrainPolicyConfig) -> float:
    """How much of the run is used: steps, or wall time when max_minutes is set (whichever is further)."""
    frac = step / cfg.steps
    if cfg.max_minutes:
        frac = max(frac, seconds / (60 * cfg.max_minutes))
    return min(1.0, frac)


def lr_at(step: int, cfg: TrainPolicyConfig, fraction: float | None = None) -> float:
    """Linear warm-up, then cosine decay to 5 % over the budget (so a time-capped run still anneals)."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = fraction if fraction is not None else step / cfg.steps
    warm = cfg.warmup_steps / cfg.steps
    progress = (progress - warm) / max(1e-9, 1 - warm)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, max(0.0, progress)))))


def optimizer_and_start(model, cfg: BCRunConfig, out: Path, rng):
    """(model, AdamW, first step, rng) for a fresh run, or, with cfg.resume and a saved
    out/train_state, the saved weights and optimiser state and the RNG streams of that step."""
    import torch

    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    if not (cfg.resume and (out / "train_state" / "state.json").exists()):
        return model, optimizer, 0, rng
    notes = model.config.notes  # what this command says about its data, seed and steps
    model = type(model).from_pretrained(out)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start, rng_state = load_train_state(out / "train_state", optimizer)
    if model.config.notes != notes:  # resumed with other data or steps: the checkpoint says both
        model.config.notes = {**notes, "resumed_at_step": start, "before_resume": model.config.notes}
    torch.manual_seed(rng_state["seed"] + start)
    return model, optimizer, start, np.random.default_rng(rng_state["seed"] + start)


def optimizer_step(model, optimizer, batch: dict, lr: float, grad_clip: float) -> dict:
    """One behaviour-cloning step at learning rate `lr`; returns the model's loss dict."""
    import torch

    for g in optimizer.param_groups:
        g["lr"] = lr
    loss, logs = model(batch)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    optimizer.step()
    return logs


def time_is_up(step: int, seconds: float, cfg: BCRunConfig) -> bool:
    return step + 1 == cfg.steps or bool(cfg.max_minutes and seconds > 60 * cfg.max_minutes)


def save_train_state(directory: Path, optimizer, step: int, rng_state: dict) -> None:
    """Optimiser state without pickle: tensors to safetensors, the rest to JSON."""
    from safetensors.torch import save_file

    directory.mkdir(parents=True, exist_ok=True)
    sd = optimizer.state_dict()
    tensors, scalars = {}, {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if hasattr(v, "shape"):
                tensors[f"{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    save_file(tensors, str(directory / "optimizer.safetensors"))
    (directory / "state.json").write_text(json.dumps(
        {"step": step, "param_groups": sd["param_groups"], "scalars": scalars, "rng": rng_state}))


def load_train_state(directory: Path, optimizer) -> tuple[int, dict]:
    from safetensors.torch import load_file

    meta = json.loads((directory / "state.json").read_text())
    tensors = load_file(str(directory / "optimizer.safetensors"))
    state: dict = {}
    for key, v in list(tensors.items()) + list(meta["scalars"].items()):
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    optimizer.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    return int(meta["step"]), meta["rng"]


def train_policy(cfg: TrainPolicyConfig) -> dict:
    import torch
    from tqdm import tqdm

    from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.policy_eval import PolicyEvalConfig, evaluate_policy
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from lcb_ros.training.collect import CollectConfig, collect

    if cfg.data:
        from sim_bridge.dataset import EpisodeDataset

    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    encoder = TextEncoder.load()

    overrides = dict(cfg.policy)
    history = overrides.get("history_length", PolicyConfig.history_length)
    # --set image_width/height is the policy's input size. Frames may be stored at an integer
    # multiple of it (the model box-averages them down: 160x90 datasets train an 80x45 policy).
    input_size = (overrides.pop("image_width", None), overrides.pop("image_height", None))
    episodes = []
    for d in cfg.data:
        ds = EpisodeDataset(d)
        routes = {m.get("expert_routes", "all") for m in ds.metas}
        if routes - {cfg.expert_routes}:
            raise ValueError(f"dataset {d!r} was made with expert routes {sorted(routes)} but expert_routes is "
                             f"{cfg.expert_routes!r}: DAgger labels would come from another expert")
        episodes += [ds[i] for i in range(len(ds))]
    if cfg.collect_episodes:
        # collected frames match the datasets' (one frame tensor), else the policy's input size
        frame_w, frame_h = ((episodes[0].rgb.shape[2], episodes[0].rgb.shape[1]) if episodes else
                            (input_size[0] or 160, input_size[1] or 90))
        episodes += collect(CollectConfig(families=cfg.eval_families, episodes_per_family=cfg.collect_episodes,
                                          seed=cfg.collect_seed, noise_std=cfg.collect_noise_std,
                                          image_width=frame_w, image_height=frame_h,
                                          expert_routes=cfg.expert_routes))
    step_cfg = StepDatasetConfig(history_length=history, preload=True,
                                 anchors=overrides.get("goal_memory", PolicyConfig.goal_memory))
    steps_ds = StepDataset(episodes, step_cfg, encoder=encoder)
    width, height = steps_ds.image_size
    input_w, input_h = input_size[0] or width, input_size[1] or height
    if width % input_w or height % input_h or width // input_w != height // input_h:
        raise ValueError(f"policy input {input_w}x{input_h} (--set image_width/image_height) is not the frames' "
                         f"{width}x{height} divided by one integer")
    policy_cfg = PolicyConfig(image_width=input_w, image_height=input_h, latent_dim=encoder.dim,
                              notes={"data": list(cfg.data), "seed": cfg.seed, "steps": cfg.steps},
                              **overrides)
    model = PolicyModel(policy_cfg)
    stats = steps_ds.compute_stats()
    model.set_normalization(stats)
    model, optimizer, start, rng = optimizer_and_start(model, cfg, out, rng)
    (out / "train_config.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    print(f"policy: {model.num_parameters():,} parameters; {len(steps_ds):,} steps from "
          f"{len(steps_ds.episode_ids)} episodes, {len(steps_ds.unique_instructions)} instructions, "
          f"frames {width}x{height}, policy input {input_w}x{input_h}", flush=True)

    def evaluate(tag: str) -> dict:
        runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0))
        res = evaluate_policy(runner, encoder, PolicyEvalConfig(
            families=cfg.eval_families, episodes=cfg.eval_episodes, seed=cfg.eval_seed,
            max_steps=cfg.eval_max_steps))
        model.train()
        print(f"eval {tag}: mean {res['mean_success']:.3f} " +
              " ".join(f"{k}={v:.2f}" for k, v in res["per_family"].items()) + f" ({res['seconds']}s)", flush=True)
        return res

    log = open(out / "train_log.jsonl", "a" if start else "w")   # a fresh run does not add to an old log
    t0 = time.perf_counter()
    best = -1.0
    evals = []
    dagger_episodes: list = []
    model.train()
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc="policy", mininterval=5)
    step = start
    dagger_at = [(r + 1) / (cfg.dagger_rounds + 1) for r in range(cfg.dagger_rounds)]
    for step in bar:
        fraction = budget_fraction(step, time.perf_counter() - t0, cfg)
        if dagger_at and fraction >= dagger_at[0]:
            dagger_at.pop(0)
            runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0))
            new = collect(CollectConfig(families=cfg.eval_families, episodes_per_family=cfg.dagger_episodes,
                                        seed=cfg.collect_seed + 10_000 * (len(dagger_episodes) + 1),
                                        image_width=width, image_height=height,
                                        max_steps=cfg.dagger_max_steps, expert_routes=cfg.expert_routes),
                          runner=runner, encoder=encoder)
            dagger_episodes += new
            print(f"dagger at step {step}: +{len(new)} episodes, policy success "
                  f"{np.mean([e.success for e in new]):.2f}", flush=True)
            steps_ds = StepDataset(episodes + dagger_episodes, step_cfg, encoder=encoder)
            model.train()
        batch = steps_ds.get_batch(rng.integers(0, len(steps_ds), cfg.batch_size))
        logs = optimizer_step(model, optimizer, batch, lr_at(step, cfg, fraction), cfg.grad_clip)
        done = time_is_up(step, time.perf_counter() - t0, cfg)
        if (step + 1) % cfg.log_every == 0 or done:
            rec = {"step": step + 1, "lr": lr_at(step, cfg, fraction), "seconds": round(time.perf_counter() - t0, 1), **logs}
            log.write(json.dumps(rec) + "\n")
            log.flush()
            post = {"mse": f"{logs['mse']:.4f}", "l1_mm": f"{1000 * logs['l1_m']:.2f}"}
            if "block_err_cm" in logs:
                post["block_cm"] = f"{logs['block_err_cm']:.1f}"
            bar.set_postfix(post)
        if (step + 1) % cfg.save_every == 0 or done:
            model.save_pretrained(out)
            save_train_state(out / "train_state", optimizer, step + 1, {"seed": cfg.seed})
        if cfg.eval_episodes and ((cfg.eval_every and (step + 1) % cfg.eval_every == 0) or done):
            res = evaluate(f"step {step + 1}")
            res["step"] = step + 1
            evals.append({k: v for k, v in res.items() if k != "episodes"})
            (out / "eval.json").write_text(json.dumps(evals, indent=2) + "\n")
            if res["mean_success"] > best:
                best = res["mean_success"]
                model.save_pretrained(out / "best")
                (out / "best" / "eval.json").write_text(json.dumps(res, indent=2) + "\n")
        if done:
            break
    log.close()
    minutes = (time.perf_counter() - t0) / 60
    summary = {"steps": step + 1, "minutes": round(minutes, 2), "final_mse": logs["mse"], "evals": evals}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"done: {step + 1} steps in {minutes:.1f} min -> {out}", flush=True)
    return summary
