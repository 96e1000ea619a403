"""Closed-form warm start of the z_ACT head: ridge regression from `<ACT>` states onto g_txt.

Why: the policy was trained on text embeddings and standardises its latent per dimension, so it
only works where z_ACT lands close to the instruction's embedding. The CLIP term alone only asks
z_ACT to be nearer its own instruction than the batch's others: the planner trained that way
(phase C) was 4.0 away from g_txt in the policy's standardised units (mean squared error, the
`error_before` of `lcb train lcb`'s first log line), the ridge head 0.08 on the same states. The
best linear head for the current hidden states is one least-squares solve away, so the gradient
phase starts from it, and the run ends with another solve (the states move under training).

The ridge strength is chosen on held-out instructions (never on held-out rows of a seen one) from
a grid relative to the mean eigenvalue of the centred Gram matrix, and the error is measured in
the policy's standardised latent space when a policy is given.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from lcb_ros.training.losses import alignment_loss

RIDGE_GRID = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
HOLDOUT_SHARE = 0.2
# refine_for_policy: Adam from the ridge solution (its weights are ~1e-3: larger steps leave it).
REFINE_STEPS = 1500
REFINE_LR = 1e-5


@torch.no_grad()
def collect_act_states(planner, sampler, rows: int, batch_size: int, device, autocast) -> tuple:
    """(hidden (N, H), g_txt (N, D)) for >= `rows` actionable samples drawn from `sampler`."""
    hidden, targets, step = [], [], 0
    while sum(len(h) for h in hidden) < rows:
        batch = sampler.sample(step, batch_size)
        step += 1
        acts = batch["acts"]
        if not acts.any():
            continue
        with autocast():
            out = planner(batch["input_ids"].to(device), batch["attention_mask"].to(device),
                          batch["images"].to(device), None, need_logits=False)
        hidden.append(out["act_hidden"][acts.to(device)].float().cpu())   # (A, H)
        targets.append(batch["policy"]["latent"][acts].float())           # (A, D)
    return torch.cat(hidden)[:rows], torch.cat(targets)[:rows]


def _instruction_ids(g: torch.Tensor) -> torch.Tensor:
    """One id per distinct target vector (= per distinct instruction)."""
    return torch.unique(g, dim=0, return_inverse=True)[1]


def _solve(h: torch.Tensor, g: torch.Tensor, ridge: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Ridge on centred data (the bias is not shrunk). Returns W (H, D), b (D,)."""
    h_mean, g_mean = h.mean(0), g.mean(0)
    x, y = (h - h_mean).double(), (g - g_mean).double()
    gram = x.T @ x                                                  # (H, H)
    lam = ridge * float(torch.trace(gram)) / gram.shape[0]
    w = torch.linalg.solve(gram + lam * torch.eye(gram.shape[0], dtype=gram.dtype), x.T @ y)
    return w.float(), (g_mean - h_mean @ w.float())


def _error(h, g, w, b, scale) -> float:
    return float(alignment_loss(h @ w + b, g, scale))


def fit_ridge_head(hidden: torch.Tensor, targets: torch.Tensor, scale: torch.Tensor | None = None,
                   seed: int = 0) -> dict:
    """Choose the ridge on held-out instructions, refit on all rows. Returns W, b and the metrics."""
    if hidden.ndim != 2 or targets.ndim != 2 or len(hidden) != len(targets):
        raise ValueError(f"hidden and targets must be (N, H) and (N, D), got {tuple(hidden.shape)}, {tuple(targets.shape)}")
    ids = _instruction_ids(targets)
    n_ids = int(ids.max()) + 1
    if n_ids < 2:
        raise ValueError(f"a head fit needs samples of at least 2 distinct instructions, got {n_ids}")
    scale = torch.ones(targets.shape[1]) if scale is None else scale.float().cpu()
    gen = torch.Generator().manual_seed(seed)
    held_ids = torch.randperm(n_ids, generator=gen)[:max(1, int(HOLDOUT_SHARE * n_ids))]
    held = torch.isin(ids, held_ids)
    errors = {}
    for ridge in RIDGE_GRID:
        w, b = _solve(hidden[~held], targets[~held], ridge)
        errors[ridge] = _error(hidden[held], targets[held], w, b, scale)
    best = min(errors, key=errors.get)
    w, b = _solve(hidden, targets, best)
    return {"weight": w, "bias": b, "ridge": best, "heldout_error": errors[best],
            "heldout_errors": {str(k): v for k, v in errors.items()}, "rows": len(hidden), "instructions": n_ids}


def slot_choice(policy, z: torch.Tensor) -> torch.Tensor:
    """(N, 2, S) logits of the policy's block-slot choice (moved block, reference block) for latents
    z; gradients reach z only (the policy's weights are read detached: it may be in a joint phase)."""
    select, dev = policy.slots.select, z.device
    zs = (z.float() - policy.latent_mean.detach().to(dev)) / policy.latent_std.detach().to(dev)  # (N, D)
    return F.linear(zs, select.weight.detach().to(dev), select.bias.detach().to(dev)).view(len(z), 2, -1)


def refine_for_policy(fit: dict, hidden: torch.Tensor, targets: torch.Tensor, policy, weight: float,
                      normalize: bool, steps: int = REFINE_STEPS, lr: float = REFINE_LR) -> dict:
    """Gradient steps from the ridge solution on the standardised error + weight x KL(the policy's
    block-slot choice on g_txt || on z_ACT). Returns the refined W, b and both choice agreements.

    Why: an instruction and its role swap ("the blue cube to the green star" / "the green star to
    the blue cube") are about as close in the policy's standardised space as the ridge head's error
    (benchmarks/latent_choice.py measures both), so least squares alone leaves z_ACT choosing the
    reference block as the one to move on a few per cent of rows. The choice is a softmax over 8
    slots: a KL on it spends the head's error where the policy is sensitive (docs/architecture.md,
    "Training the planner", has the measured effect).
    """
    h, g = hidden.float(), targets.float().to(hidden.device)   # the policy stays where it is (slot_choice)
    with torch.no_grad():
        want = slot_choice(policy, g).softmax(-1)                      # (N, 2, S) the choice on g_txt

    def latent(w, b):
        z = h @ w + b                                                   # (N, D)
        return F.normalize(z, dim=-1) if normalize else z

    def agreement(w, b) -> float:
        with torch.no_grad():
            return float((slot_choice(policy, latent(w, b)).argmax(-1)[:, 0] == want.argmax(-1)[:, 0]).float().mean())

    w = fit["weight"].clone().to(h.device).requires_grad_(True)
    b = fit["bias"].clone().to(h.device).requires_grad_(True)
    before = agreement(w, b)
    opt = torch.optim.Adam([w, b], lr=lr)
    scale = policy.latent_std.detach().to(h.device)
    for _ in range(steps):
        z = latent(w, b)
        kl = F.kl_div(slot_choice(policy, z).log_softmax(-1), want, reduction="batchmean") / 2
        loss = alignment_loss(z, g, scale) + weight * kl
        opt.zero_grad()
        loss.backward()
        opt.step()
    return {"weight": w.detach(), "bias": b.detach(), "choice_agreement_before": before,
            "choice_agreement_after": agreement(w, b), "choice_kl": float(kl.detach())}


@torch.no_grad()
def warm_start_act_head(planner, sampler, rows: int, batch_size: int, device, autocast,
                        scale: torch.Tensor | None, seed: int, policy=None, slot_weight: float = 0.0) -> dict:
    """Fit planner.act_head in place; returns what to log (errors in the policy's standardised
    latent space when `scale` is its latent std). With a policy that has block slots and
    slot_weight > 0, the ridge solution is refined by refine_for_policy."""
    was_training = planner.training
    planner.eval()
    hidden, targets = collect_act_states(planner, sampler, rows, batch_size, device, autocast)
    head = planner.act_head
    scale_cpu = torch.ones(targets.shape[1]) if scale is None else scale.float().cpu()

    def z_error():   # what the policy sees: the head's output after the planner's normalisation
        z = planner.z_from_hidden(hidden.to(device)).float().cpu()
        return float(alignment_loss(z, targets, scale_cpu)), float(F.cosine_similarity(z, targets).mean())

    before, _ = z_error()
    fit = fit_ridge_head(hidden, targets, scale_cpu, seed)
    logs = {}
    if slot_weight > 0 and policy is not None and getattr(policy, "slots", None) is not None:
        with torch.enable_grad():
            refined = refine_for_policy(fit, hidden, targets, policy, slot_weight, planner.config.normalize_latent)
        fit.update(weight=refined["weight"].cpu(), bias=refined["bias"].cpu())
        logs = {"slot_weight": slot_weight, **{k: v for k, v in refined.items() if k not in ("weight", "bias")}}
    head.weight.copy_(fit["weight"].T.to(head.weight))
    head.bias.copy_(fit["bias"].to(head.bias))
    planner.train(was_training)
    after, cosine = z_error()
    return {"head_init": "ridge", "rows": fit["rows"], "instructions": fit["instructions"], "ridge": fit["ridge"],
            "error_before": before, "error_after": after, "heldout_error": fit["heldout_error"], "fit_cosine": cosine,
            **logs}
