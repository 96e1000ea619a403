"""The training loop behind `lcb train lcb` / `lcb train language-planner` (config: train_lcb.py)."""
from __future__ import annotations

import json
import os
import signal
import threading
import time
from contextlib import nullcontext
from dataclasses import asdict, replace
from pathlib import Path

import torch

from lcb_ros.training.lcb_batches import layout_for
from lcb_ros.training.losses import alignment_loss, clip_loss, policy_loss, retrieval_top1
from lcb_ros.training.train_lcb import TrainLCBConfig, _lr_factor


def _device(cfg: TrainLCBConfig) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    return torch.device("cpu")


def _use_bf16(cfg: TrainLCBConfig, device: torch.device) -> bool:
    if cfg.bf16 != "auto":
        return cfg.bf16 == "on"
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    # On CPU bf16 pays off only with native bf16 instructions (AVX-512 BF16 / AMX): ≈2× per step here.
    check = getattr(torch.cpu, "_is_avx512_bf16_supported", None)
    return bool(check and check())


def _distributed(device: torch.device) -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if world > 1:
        return torch.distributed.get_rank(), world
    return 0, 1


def _elapsed(t_start: float, before: float, world: int, device: torch.device) -> float:
    """Wall seconds of the run so far (`before`: earlier sessions', on resume), the slowest rank's on
    every rank: ranks must anneal and stop at the same step, or one waits forever in an all-reduce."""
    seconds = before + time.perf_counter() - t_start
    if world > 1:
        t = torch.tensor([seconds], dtype=torch.float64, device=device)
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
        seconds = float(t)
    return seconds


class StopRequest:
    """SIGINT / SIGTERM (Ctrl-C, a closed session) ask the loop to stop after the step in flight and
    save it, so `--resume` loses nothing; a second signal stops at once. Only in a single-process run
    on the main thread: DDP ranks must stop at the same step, and they keep the default behaviour."""

    def __init__(self, active: bool):
        self.active = active and threading.current_thread() is threading.main_thread()
        self.signal: str | None = None
        self._previous = {}

    def _handle(self, signum, frame):
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signal.Signals(signum).name

    def __enter__(self):
        if self.active:
            self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, handler in self._previous.items():
            signal.signal(s, handler)


# The optimiser's parameter groups, in the order they are built (+ the policy in the joint phase).
PARAM_GROUPS = ("lora", "act_row", "side", "act_head", "policy")


def _group_grad_norms(opt) -> dict[str, float]:
    """Each parameter group's gradient norm before clipping: the one global clip scales every
    group by the total norm, so the total alone cannot say which part a large gradient came from."""
    norms = {}
    for name, group in zip(PARAM_GROUPS, opt.param_groups):
        grads = [p.grad.detach().float().norm() for p in group["params"] if p.grad is not None]
        norms[name] = float(torch.stack(grads).norm()) if grads else 0.0
    return norms


def save_optimizer(opt, directory: Path, step: int, extra: dict) -> None:
    """Optimizer state as safetensors (tensors) + JSON (scalars): no pickle."""
    from safetensors.torch import save_file

    directory.mkdir(parents=True, exist_ok=True)
    state = opt.state_dict()
    tensors, scalars = {}, {}
    for pid, st in state["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"{pid}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars[f"{pid}.{k}"] = v
    save_file(tensors, str(directory / "optimizer.safetensors"))
    (directory / "state.json").write_text(json.dumps({"step": step, "param_groups": state["param_groups"],
                                                      "scalars": scalars, **extra}, indent=1))


def load_optimizer(opt, directory: Path) -> dict:
    from safetensors.torch import load_file

    meta = json.loads((directory / "state.json").read_text())
    state = {}
    for key, v in load_file(str(directory / "optimizer.safetensors")).items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    for key, v in meta["scalars"].items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    if len(meta["param_groups"]) != len(opt.param_groups):   # e.g. saved before the head had its own group
        raise ValueError(f"{directory} holds an optimizer of {len(meta['param_groups'])} parameter groups, this "
                         f"run has {len(opt.param_groups)}: it cannot be resumed by this code; start from its "
                         f"planner with --init instead")
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    return meta


def _build(cfg: TrainLCBConfig, latent_dim: int, dtype, out: Path, planner_defaults: dict, policy=None,
           encoder=None):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner

    overrides = {**planner_defaults, **cfg.planner, "interface": cfg.interface, "latent_dim": latent_dim}
    if overrides.get("object_tokens") and not overrides.get("detector"):
        if policy is None or getattr(policy, "slots", None) is None:
            raise ValueError("object_tokens needs a policy with block slots to copy the detector from; "
                             f"policy={cfg.policy!r}")
        overrides["detector"] = {k: v for k, v in policy.config.to_dict().items() if k != "notes"}
    torch.manual_seed(cfg.seed)
    if cfg.resume and (out / "planner" / "config.json").is_file():
        planner = LCBPlanner.from_pretrained(out / "planner", dtype=dtype)
    elif cfg.init:
        planner = LCBPlanner.from_pretrained(cfg.init, dtype=dtype, config_overrides=overrides)
    else:
        planner = LCBPlanner.build(PlannerConfig(**overrides), dtype=dtype)
    if planner.object_tokens is not None and not planner.detector_loaded:
        from lcb_ros.planner.object_tokens import REFERENCE_INSTRUCTION
        planner.load_detector(policy, torch.as_tensor(encoder.encode_one(REFERENCE_INSTRUCTION)))
    for p in planner.trainable_parameters():   # master weights in fp32 even over a bf16 base
        p.data = p.data.float()
    return planner


def _replay(cfg, planner, dtype) -> dict:
    if cfg.replay_prob == 0:
        return {}
    if cfg.replay_file:
        data = json.loads(Path(cfg.replay_file).read_text())
        unknown = sorted(set(data) - {"short", "full"})
        if unknown:
            raise ValueError(f"replay_file {cfg.replay_file!r} has unknown modes {unknown}")
        return {m: {p: a for p, a in d.items() if a.strip()} for m, d in data.items()}
    from lcb_ros.chat_data import load_lines
    from lcb_ros.planner.replay import cached_answers

    prompts = load_lines("general_prompts_train.txt")
    disable = getattr(planner.llm, "disable_adapter", None)
    out = {}
    with disable() if disable else nullcontext():   # the base model's own answers
        for mode in ("short", "full"):
            answers = cached_answers(planner.config.llm, planner.llm, planner.tokenizer, prompts,
                                     planner.config.system_prompt(mode),
                                     suppress_ids=(planner.act_id, planner.image_id))
            out[mode] = {p: a for p, a in answers.items() if a.strip()}   # an empty reply teaches nothing
    return out


def reply_exact_by_form(exact: torch.Tensor, forms, wanted) -> dict:
    """{"exact_<form>": share of this batch's rows of that form whose whole reply the teacher-forced
    greedy prediction gets right} for the forms in `wanted` the batch has; exact is the planner
    forward's reply_exact (B,). The LM loss averages over every reply token, so it hides whether
    the few tokens that depend on the frame (the block a scene question names) are learnt; this
    does not."""
    out = {}
    for form in wanted:
        rows = [i for i, f in enumerate(forms) if f == form]
        if rows:
            out[f"exact_{form}"] = float(exact[rows].float().mean())
    return out


# Forms whose reply depends on the frame. A short long-horizon reply ("Sure, <ACT>.") states no
# step, so only full-mode long-horizon rows count (as "long_horizon:<stage>:full").
EXACT_FORMS = ("scene_question", "partner_question", "reasoning", "long_horizon:start:full",
               "long_horizon:regular:full", "long_horizon:transition:full")


def _exact_forms(batch) -> list[str]:
    return [f"{f}:{m}" if f.startswith("long_horizon:") else f for f, m in zip(batch["forms"], batch["modes"])]


def run(cfg: TrainLCBConfig) -> dict:
    from tqdm import tqdm

    from lcb_ros.chat_data import ChatDataConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler

    layout = layout_for(cfg.robot)
    torch.set_num_threads(cfg.threads)
    device = _device(cfg)
    rank, world = _distributed(device)
    bf16 = _use_bf16(cfg, device)
    dtype = torch.bfloat16 if bf16 else torch.float32
    out = Path(cfg.out)
    encoder = TextEncoder.load()
    if cfg.policy == "none":   # allowed only without policy terms (checked in TrainLCBConfig)
        policy, policy_dir = None, "none"
    else:
        policy_dir = Path(cfg.policy) if cfg.policy else layout.default_policy()
        if cfg.resume and (out / "policy" / "config.json").is_file():
            policy_dir = out / "policy"
        policy = layout.load_policy(policy_dir).to(device).eval().requires_grad_(False)
        if encoder.dim != policy.config.latent_dim:
            raise ValueError(f"policy latent_dim {policy.config.latent_dim} != text encoder dim {encoder.dim}")
    steps_ds = layout.step_datasets(cfg.data, policy, encoder)

    planner = _build(cfg, encoder.dim, dtype, out, layout.planner_defaults, policy, encoder)
    if cfg.activation_checkpointing:
        planner.enable_activation_checkpointing()
    layout.check(steps_ds, planner.config)
    replay = _replay(cfg, planner, dtype)
    chat_cfg = ChatDataConfig(explain_first_prob=cfg.explain_first_prob, short_prob=cfg.short_prob,
                              scene_question_prob=cfg.scene_question_prob,
                              partner_question_prob=cfg.partner_question_prob, reasoning_hops=cfg.reasoning_hops,
                              shuffle_partners=cfg.shuffle_partners, replan_every=cfg.replan_every,
                              first_hop_form=planner.config.scene_text_form,
                              partner_form=planner.config.partner_form,
                              sort_checks=planner.config.sort_checks,
                              sort_check_form=planner.config.sort_check_form,
                              sort_previous_step=planner.config.sort_previous_step)
    sampler = PlannerBatchSampler(steps_ds, planner.tokenizer, planner.config, chat_cfg, replay,
                                  cfg.replay_prob, cfg.seed, rank, layout.step_sample, planner.image_texts)
    planner.to(device).train()
    autocast = (lambda: torch.autocast(device.type, dtype=torch.bfloat16)) if bf16 else nullcontext
    resuming = cfg.resume and (out / "train_state" / "state.json").is_file()

    def fit_head() -> dict:
        from lcb_ros.training.head_fit import warm_start_act_head

        # the questions carry no <ACT>: the fit would only pay their forward passes
        fit_cfg = replace(chat_cfg, scene_question_prob=0.0, partner_question_prob=0.0)
        fit_sampler = PlannerBatchSampler(steps_ds, planner.tokenizer, planner.config, fit_cfg, {}, 0.0,
                                          cfg.seed + 7919, step_sample=layout.step_sample,
                                          image_texts=planner.image_texts)
        return warm_start_act_head(planner, fit_sampler, cfg.head_init_rows, cfg.batch_size, device, autocast,
                                   None if policy is None else policy.latent_std, cfg.seed,
                                   policy=policy, slot_weight=cfg.head_slot_weight)

    head_fit = None
    if cfg.interface == "act" and cfg.head_init == "ridge" and not resuming and rank == 0:
        # rank 0 only: DistributedDataParallel broadcasts rank 0's weights when it wraps the model
        head_fit = fit_head()
    # the policy's latent std, frozen at the cold start's value (it is a buffer, not trained)
    latent_scale = None if policy is None else policy.latent_std.detach().clone()
    model = planner
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(planner, find_unused_parameters=True)
    side = [p for n, p in planner.named_parameters() if p.requires_grad and n.split(".")[0] in ("vision", "projector", "object_tokens")]
    head = [p for n, p in planner.named_parameters() if p.requires_grad and n.split(".")[0] == "act_head"]
    head_lr = cfg.act_head_lr()
    llm_named = [(n, p) for n, p in planner.named_parameters() if p.requires_grad and n.startswith("llm.")]
    act_row = [p for n, p in llm_named if "trainable_tokens_delta" in n]
    lora = [p for n, p in llm_named if "trainable_tokens_delta" not in n]
    opt = torch.optim.AdamW([{"params": lora, "lr": cfg.lr, "base_lr": cfg.lr},
                             {"params": act_row, "lr": cfg.lr_act_row, "base_lr": cfg.lr_act_row},
                             {"params": side, "lr": cfg.lr_vision, "base_lr": cfg.lr_vision},
                             {"params": head, "lr": head_lr, "base_lr": head_lr}], weight_decay=0.0)
    total = cfg.steps + cfg.joint_steps
    policy_model = policy

    def enter_joint():
        nonlocal policy_model
        policy.train().requires_grad_(True)
        policy_model = policy if world == 1 else torch.nn.parallel.DistributedDataParallel(policy)
        opt.add_param_group({"params": list(policy.parameters()), "lr": cfg.lr_policy, "base_lr": cfg.lr_policy})

    start, seconds_before = 0, 0.0
    if resuming:
        state = json.loads((out / "train_state" / "state.json").read_text())
        start, seconds_before = state["step"], state.get("seconds", 0.0)
        if start >= cfg.steps and cfg.joint_steps:
            enter_joint()
        load_optimizer(opt, out / "train_state")
    log_path = out / "log.jsonl"
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        if head_fit is not None:
            with log_path.open("a") as f:
                f.write(json.dumps({"step": 0, **head_fit}) + "\n")
    t_start, metrics = time.perf_counter(), {}
    seconds = seconds_before
    time_used = seconds / (60 * cfg.max_minutes) if cfg.max_minutes else 0.0
    bar = tqdm(range(start, total), initial=start, total=total, disable=not cfg.progress or rank != 0,
               desc=f"train {cfg.interface}")

    def save(step: int, finished: bool = False):
        if rank != 0:
            return
        planner.save_pretrained(out / "planner")
        (out / "planner" / "training.json").write_text(json.dumps(
            {"config": asdict(cfg), "step": step, "finished": finished, "policy": str(policy_dir), "bf16": bf16,
             "world_size": world,
             "lr_act_head": head_lr,
             "metrics": metrics}, indent=1, default=str))
        if cfg.joint_steps and step > cfg.steps:
            policy.save_pretrained(out / "policy")
        save_optimizer(opt, out / "train_state", step, {"seed": cfg.seed, "seconds": seconds})

    done, stop = start, StopRequest(active=world == 1)   # done: steps taken, this session's and before
    with stop:
        for step in bar:
            if step == cfg.steps and cfg.joint_steps and policy_model is policy and not policy.training:
                enter_joint()
            for g in opt.param_groups:
                g["lr"] = g["base_lr"] * _lr_factor(step, total, cfg.warmup_steps, time_used)
            t0 = time.time()
            first_drop = not sampler.too_long
            batch = sampler.sample(step, cfg.batch_size)
            if first_drop and sampler.too_long and rank == 0:
                bar.write(f"step {step + 1}: dropped a {sampler.too_long[0]}-token row (max_prompt_tokens="
                          f"{planner.config.max_prompt_tokens}); later drops are counted in log.jsonl (too_long_rows)")
            ids, mask, labels = (batch[k].to(device) for k in ("input_ids", "attention_mask", "labels"))
            acts = batch["acts"].to(device)
            pb = {k: v[batch["acts"]].to(device) for k, v in batch["policy"].items() if k in layout.policy_keys}
            if policy is not None:
                pb = layout.policy_inputs(pb, policy)
            zero = torch.zeros((), device=device)
            with autocast():
                result = model(ids, mask, batch["images"].to(device), labels, need_logits=False)
                z = result["z_act"][acts]                                         # (A, latent)
                lm = result["lm_loss"]
                clip = clip_loss(z, pb["latent"], batch["target_ids"].to(device)[acts], cfg.clip_temperature) \
                    if cfg.lambda_clip and len(z) >= 2 else zero
                pol = policy_loss(policy_model, pb, z)[0] if cfg.lambda_policy and len(z) else zero
                align = alignment_loss(z, pb["latent"], latent_scale) if cfg.lambda_align and len(z) else zero
                loss = cfg.lambda_policy * pol + cfg.lambda_lm * lm + cfg.lambda_clip * clip + cfg.lambda_align * align
            opt.zero_grad(set_to_none=True)
            loss.backward()
            logging = (step + 1) % cfg.log_every == 0 or step + 1 == total
            group_norms = _group_grad_norms(opt) if logging else {}
            grad_norm = torch.nn.utils.clip_grad_norm_([p for g in opt.param_groups for p in g["params"]], cfg.grad_clip)
            opt.step()
            done = step + 1
            if logging:
                top1 = retrieval_top1(z.detach(), pb["latent"], batch["target_ids"].to(device)[acts]) if len(z) else float("nan")
                metrics = {"step": step + 1, "loss": float(loss.detach()), "lm": float(lm.detach()), "clip": float(clip.detach()),
                           "align": float(align.detach()),
                           "policy": float(pol.detach()), "z_top1": top1, "act_rows": int(acts.sum()),
                           "too_long_rows": len(sampler.too_long),
                           "grad_norm": float(grad_norm), "grad_norm_groups": group_norms,
                           "lr": opt.param_groups[0]["lr"], "s_per_step": time.time() - t0,
                           **reply_exact_by_form(result["reply_exact"], _exact_forms(batch), EXACT_FORMS)}
                if rank == 0:
                    with log_path.open("a") as f:
                        f.write(json.dumps(metrics) + "\n")
                    bar.set_postfix({k: round(v, 3) for k, v in metrics.items() if k in ("lm", "clip", "align", "policy", "z_top1")})
            # every run records its time (a resumed run may be given max_minutes); ranks agree only when it counts
            seconds = _elapsed(t_start, seconds_before, world if cfg.max_minutes else 1, device)
            if cfg.max_minutes:
                time_used = seconds / (60 * cfg.max_minutes)
            if (step + 1) % cfg.save_every == 0:
                save(step + 1)
            if time_used >= 1:
                bar.write(f"stopping at step {step + 1}: max_minutes={cfg.max_minutes} reached")
                break
            if stop.signal:
                if done % cfg.save_every:
                    save(done)
                bar.write(f"stopped by {stop.signal} after step {done}, saved: --resume goes on from there")
                break
    if stop.signal:   # not finished: no closing refit, and the caller is told
        return {**metrics, "stopped_by": stop.signal, "stopped_at_step": done}
    if cfg.interface == "act" and cfg.head_refit:
        if rank == 0:
            refit = fit_head()
            with log_path.open("a") as f:
                f.write(json.dumps({"step": done, "head_refit": True, **refit}) + "\n")
            metrics["head_refit_error"] = refit["error_after"]
        if world > 1:   # the other ranks take rank 0's head
            for p in planner.act_head.parameters():
                torch.distributed.broadcast(p.data, 0)
    save(done, finished=True)   # the mark `lcb train recipe` reads: steps, closing refit and all
    with torch.no_grad():   # equal on every rank iff DDP kept the replicas in sync
        metrics["trainable_checksum"] = float(sum(p.double().sum() for p in planner.trainable_parameters()))
    return metrics
