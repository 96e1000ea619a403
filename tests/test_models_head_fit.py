"""The ridge warm start of the z_ACT head: it recovers a linear map, picks its ridge on held-out
instructions, and on the tiny planner moves z_ACT towards the instructions' embeddings; the alignment
term's units."""
from __future__ import annotations

from contextlib import nullcontext

import pytest
import torch

from test_models_train_lcb import _setup, workdir  # noqa: F401  (module fixture)


def _linear_problem(n_instructions=40, per=5, hidden=24, dim=6, noise=0.0, seed=0):
    gen = torch.Generator().manual_seed(seed)
    w = torch.randn(hidden, dim, generator=gen)
    codes = torch.randn(n_instructions, hidden, generator=gen)
    h = codes.repeat_interleave(per, 0)                # the rows of one instruction
    g = (codes @ w + 0.5).repeat_interleave(per, 0)    # share their target exactly
    return h + noise * torch.randn(h.shape, generator=gen), g


def test_ridge_fit_recovers_a_linear_map_and_reports_its_choice():
    from lcb_ros.training.head_fit import RIDGE_GRID, fit_ridge_head

    h, g = _linear_problem()
    fit = fit_ridge_head(h, g)
    assert fit["instructions"] == 40 and fit["rows"] == 200 and fit["ridge"] in RIDGE_GRID
    assert torch.allclose(h @ fit["weight"] + fit["bias"], g, atol=0.05)
    assert fit["heldout_error"] == min(fit["heldout_errors"].values()) < 1e-3


def test_the_policy_aware_refinement_makes_z_choose_the_blocks_the_text_chooses():
    import torch.nn.functional as F

    from lcb_ros.policy import PolicyConfig, PolicyModel
    from lcb_ros.training.head_fit import fit_ridge_head, refine_for_policy, slot_choice

    torch.manual_seed(0)
    policy = PolicyModel(PolicyConfig.tiny(latent_dim=6)).eval()   # 8 block slots
    h, g = _linear_problem(n_instructions=60, per=4, hidden=30, noise=3.0)
    fit = fit_ridge_head(h, g)
    want = slot_choice(policy, g).softmax(-1)
    kl_ridge = float(F.kl_div(slot_choice(policy, h @ fit["weight"] + fit["bias"]).log_softmax(-1), want,
                              reduction="batchmean") / 2)
    out = refine_for_policy(fit, h, g, policy, weight=50.0, normalize=False, steps=300, lr=1e-2)
    assert out["choice_kl"] < kl_ridge
    assert out["choice_agreement_before"] < out["choice_agreement_after"]
    assert out["weight"].shape == fit["weight"].shape and not any(p.grad is not None for p in policy.parameters())


def test_noisy_features_choose_a_stronger_ridge():
    from lcb_ros.training.head_fit import fit_ridge_head

    clean = fit_ridge_head(*_linear_problem(n_instructions=60, per=4, hidden=30))
    noisy = fit_ridge_head(*_linear_problem(n_instructions=60, per=4, hidden=30, noise=3.0))
    assert noisy["ridge"] > clean["ridge"]


def test_bad_shapes_and_a_single_instruction_are_refused():
    from lcb_ros.training.head_fit import fit_ridge_head

    with pytest.raises(ValueError, match=r"\(10, 3\)"):
        fit_ridge_head(torch.zeros(10, 3), torch.zeros(9, 2))
    with pytest.raises(ValueError, match="got 1"):
        fit_ridge_head(torch.randn(10, 3), torch.ones(10, 2))


def test_warm_start_moves_z_act_towards_the_text_embeddings(workdir):  # noqa: F811
    from lcb_ros.training.head_fit import collect_act_states, warm_start_act_head

    policy, planner, sampler = _setup(workdir)
    planner.train()
    hidden, g = collect_act_states(planner, sampler, 24, 4, torch.device("cpu"), nullcontext)
    with torch.no_grad():
        before = float(torch.nn.functional.cosine_similarity(planner.z_from_hidden(hidden), g).mean())
        info = warm_start_act_head(planner, sampler, 24, 4, torch.device("cpu"), nullcontext, policy.latent_std, 0)
        after = float(torch.nn.functional.cosine_similarity(planner.z_from_hidden(hidden), g).mean())
    assert info["rows"] == 24 and info["fit_cosine"] == pytest.approx(after, abs=1e-5)
    assert after > before + 0.1
    assert planner.training   # the fit runs in eval mode and gives the mode back


def test_alignment_loss_is_measured_in_the_policys_standardised_units():
    from lcb_ros.training.losses import alignment_loss

    g = torch.randn(4, 3)
    scale = torch.tensor([1.0, 0.5, 0.1])
    assert float(alignment_loss(g, g, scale)) == 0.0
    z = g + torch.tensor([0.1, 0.0, 0.0])
    w = g + torch.tensor([0.0, 0.0, 0.1])
    # the same offset costs 100x more on a dimension whose std is 10x smaller
    assert float(alignment_loss(w, g, scale)) == pytest.approx(100 * float(alignment_loss(z, g, scale)))
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        alignment_loss(torch.zeros(4, 2), g, None)
