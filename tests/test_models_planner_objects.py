"""Object tokens: the planner's frozen copy of the policy's block detector. Training turns them on
over a planner trained without them; the detector stays frozen and in eval mode; each block's token
follows where the detector puts it; save -> load is exact; a missing detector is refused."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from test_models_train_lcb import _config, workdir  # noqa: F401  (module fixture)


def _object_planner_settings(workdir):  # noqa: F811
    """The tiny test policy, and tiny PlannerConfig settings with object tokens from its detector."""
    from lcb_ros.policy import PolicyModel

    policy = PolicyModel.from_pretrained(workdir["policy"])
    return policy, dict(llm=workdir["llm"], latent_dim=384, image_width=32, image_height=24, vision_channels=(8, 8),
                        image_grid=(1, 2), lora_r=4, lora_alpha=8, object_tokens=True,
                        detector=policy.config.to_dict())


def test_training_turns_on_object_tokens_over_a_planner_without_them(workdir, tmp_path):  # noqa: F811
    from lcb_ros.planner import Planner, PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.policy import PolicyModel
    from lcb_ros.training.train_lcb import train_lcb

    plain = tmp_path / "plain"
    train_lcb(_config(workdir, plain, steps=1, save_every=1, replay_prob=0.0))
    out = tmp_path / "objects"
    cfg = _config(workdir, out, steps=2, init=str(plain / "planner"), replay_prob=0.0)
    cfg.planner = {**cfg.planner, "object_tokens": True}
    train_lcb(cfg)

    config = PlannerConfig.load(out / "planner" / "config.json")
    assert config.object_tokens and config.num_image_tokens == 2 + 8   # 1x2 grid + 8 blocks
    model = LCBPlanner.from_pretrained(out / "planner")
    policy = PolicyModel.from_pretrained(workdir["policy"])
    detector = model.object_tokens.detector.state_dict()
    assert all(torch.equal(detector[k], v) for k, v in policy.state_dict().items())   # copied, then frozen
    from lcb_ros.planner.object_tokens import REFERENCE_INSTRUCTION
    from lcb_ros.text_encoder import TextEncoder
    reference = torch.as_tensor(TextEncoder.load().encode_one(REFERENCE_INSTRUCTION))
    assert torch.allclose(model.object_tokens.reference_latent, reference, atol=1e-4)

    model.train()
    assert not model.object_tokens.detector.training   # planner.train() leaves the detector in eval
    assert not any(p.requires_grad for p in model.object_tokens.detector.parameters())
    r = Planner.from_pretrained(out / "planner").plan(np.zeros((24, 32, 3), np.uint8),
                                                      [{"role": "user", "content": "Can you push the red moon?"}])
    assert isinstance(r.text, str)


def test_a_blocks_token_follows_its_detection(workdir):  # noqa: F811
    from lcb_ros.planner.object_tokens import ObjectTokens
    from lcb_ros.policy import PolicyModel

    policy = PolicyModel.from_pretrained(workdir["policy"])
    tokens = ObjectTokens(policy.config.to_dict(), hidden_size=16)
    tokens.load_detector(policy, torch.randn(384))
    assert not tokens(torch.rand(1, 3, 24, 32)).any()   # fresh tokens are inert (zero output layer)
    torch.nn.init.normal_(tokens.embed[2].weight)        # as trained
    images = torch.rand(2, 3, 24, 32)
    out = tokens(images)                                            # (2, 8, 16)
    assert out.shape == (2, 8, 16)
    slots = policy.block_slot_xy(images.permute(0, 2, 3, 1) * 255, tokens.reference_latent.expand(2, -1))
    moved = slots.clone()
    moved[:, 3] += 0.5                                              # block 3 detected elsewhere
    ids = tokens.identity.expand(2, -1, -1)
    again = tokens.embed(torch.cat([ids, moved], -1))
    changed = (again - out).abs().amax(-1) > 1e-6                   # (2, 8)
    assert changed[:, 3].all() and not changed[:, [0, 1, 2, 4, 5, 6, 7]].any()


def test_a_planner_without_detector_weights_is_refused(workdir, tmp_path):  # noqa: F811
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.policy import PolicyModel

    policy = PolicyModel.from_pretrained(workdir["policy"])
    with pytest.raises(ValueError, match="num_block_slots=None"):
        PlannerConfig(object_tokens=True)
    with pytest.raises(ValueError, match="64x48"):
        PlannerConfig(object_tokens=True, image_width=64, image_height=48,
                      detector={**policy.config.to_dict(), "image_width": 24, "image_height": 24})
    config = PlannerConfig(llm=workdir["llm"], latent_dim=384, image_width=32, image_height=24, vision_channels=(8, 8),
                           image_grid=(1, 2), lora_r=4, lora_alpha=8, object_tokens=True,
                           detector=policy.config.to_dict())
    model = LCBPlanner.build(config)
    with pytest.raises(ValueError, match="no weights"):
        model.image_embeddings(torch.rand(1, 3, 24, 32))
    with pytest.raises(ValueError, match="refusing to save"):
        model.save_pretrained(tmp_path / "p")


def test_named_geometry_tokens_follow_their_names_in_the_prompt(workdir):  # noqa: F811
    """The 'named_geometry' form: each block's name is written before its placeholder, in the
    detector's slot order, and its token reads where that slot is, how far it is from each corner,
    and its share of nearness to each corner among the blocks."""
    from lcb_ros.planner import IMAGE_TOKEN, PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.prompting import training_example
    from lcb_ros.planner.object_tokens import ObjectTokens
    from lcb_ros.policy import PolicyModel
    from sim_bridge.constants import BLOCKS_8, CORNERS

    policy = PolicyModel.from_pretrained(workdir["policy"])
    with pytest.raises(ValueError, match="'names'"):
        PlannerConfig(object_tokens=True, detector=policy.config.to_dict(), object_token_form="names")
    config = PlannerConfig(llm=workdir["llm"], latent_dim=384, image_width=32, image_height=24, vision_channels=(8, 8),
                           image_grid=(1, 2), lora_r=4, lora_alpha=8, object_tokens=True,
                           detector=policy.config.to_dict(), object_token_form="named_geometry")
    text = config.image_placeholder
    assert text.count(IMAGE_TOKEN) == config.num_image_tokens == 2 + 8
    objects = text.split("Blocks: ", 1)[1]
    assert [part.split(f" {IMAGE_TOKEN}")[0] for part in objects.rstrip(".").split(", ")] == list(BLOCKS_8)

    model = LCBPlanner.build(config)
    ex = training_example(model.tokenizer, config.system_prompt("full"),
                          [{"role": "user", "content": "Which block is closest to the top left corner?"},
                           {"role": "assistant", "content": "The red moon is closest to the top left corner."}],
                          config.image_placeholder, config.max_prompt_tokens)
    assert sum(i == model.image_id for i in ex.input_ids) == config.num_image_tokens

    tokens = ObjectTokens(policy.config.to_dict(), hidden_size=16, form="named_geometry")
    slots = torch.zeros(1, 8, 2)
    slots[0, 2] = torch.tensor([1.0, -1.0])
    feats = tokens.features(slots)                                               # (1, 8, 10)
    xy = slots[0, 2] * policy.aux_std[:2] + policy.aux_mean[:2]
    for k, name in enumerate(sorted(CORNERS)):
        expected = torch.dist(xy, torch.tensor(CORNERS[name], dtype=torch.float32)) / 0.3
        assert torch.isclose(feats[0, 2, 2 + k], expected, atol=1e-5)
    assert torch.equal(feats[..., :2], slots) and feats.shape == (1, 8, 10)
    nearness = feats[0, :, 6:]                                                   # (8, 4) share per corner
    assert torch.allclose(nearness.sum(0), torch.ones(4))
    distances = feats[0, :, 2:6]
    assert torch.equal(nearness.argmax(0), distances.argmin(0))                  # the nearest block leads


def test_scene_text_states_the_detected_block_closest_to_each_corner(workdir):  # noqa: F811
    """scene_text: the prompt says, per corner, which block the detector puts closest to it, and
    moving a detection moves the sentence; the same text reaches training and inference."""
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.policy import PolicyModel
    from sim_bridge.constants import BLOCKS_8, CORNERS

    policy = PolicyModel.from_pretrained(workdir["policy"])
    with pytest.raises(ValueError, match="object_tokens=False"):
        PlannerConfig(scene_text=True)
    config = PlannerConfig(llm=workdir["llm"], latent_dim=384, image_width=32, image_height=24, vision_channels=(8, 8),
                           image_grid=(1, 2), lora_r=4, lora_alpha=8, object_tokens=True, scene_text=True,
                           detector=policy.config.to_dict())
    model = LCBPlanner.build(config)
    model.load_detector(policy, torch.randn(384))
    images = torch.rand(2, 3, 24, 32)
    tokens = model.object_tokens
    placed = torch.zeros(2, 8, 2)                       # every block at the board centre (normalised 0) ...
    for k, corner in enumerate(sorted(CORNERS)):         # ... but one block per image right by each corner
        placed[:, k] = (torch.tensor(CORNERS[corner]) - policy.aux_mean[:2]) / policy.aux_std[:2]
    placed[1, [0, 4]] = placed[1, [4, 0]]                # image 1: blocks 0 and 4 swap places
    tokens.detect = lambda imgs: placed[: len(imgs)]
    first, second = model.image_texts(images)
    for k, corner in enumerate(sorted(CORNERS)):
        assert f"the {BLOCKS_8[k]} is closest to the {corner}" in first
    assert f"the {BLOCKS_8[4]} is closest to the {sorted(CORNERS)[0]}" in second
    assert first.startswith(config.image_placeholder + "\nScene: ") and first.endswith(".")
    # corner first: the same detections, each clause naming the corner before its block
    model.config.scene_text_form = "corner_first"
    text = model.image_texts(images)[1]
    assert f"the block closest to the {sorted(CORNERS)[0]} is the {BLOCKS_8[4]}" in text
    assert text.count(" is the ") == len(CORNERS)
    # with partners, each clause carries the block's colour and shape partners
    model.config.scene_partners = True
    text = model.image_texts(images)[1]
    assert f"is the {BLOCKS_8[4]} (same color: green star, same shape: blue cube)" in text
    assert text.count("same shape: ") == len(CORNERS)
    # training's shuffle_partners: the order is drawn per clause, each name stays under its label
    import random

    rng, orders = random.Random(0), set()
    for _ in range(6):
        for clause in model.image_texts(images, rng)[1].split("; "):
            if clause.startswith(f"Scene: the block closest to the {sorted(CORNERS)[0]}") or \
                    clause.startswith(f"the block closest to the {sorted(CORNERS)[0]}"):
                assert clause.endswith(("(same color: green star, same shape: blue cube)",
                                        "(same shape: blue cube, same color: green star)"))
            orders.add(clause.split("(same ")[1].split(":")[0])
    assert orders == {"color", "shape"}
    assert model.image_texts(images)[1] == text                   # without a generator: the fixed order
    # partner_form "value": each partner after the word it shares, as two-hop answers say it
    model.config.partner_form = "value"
    assert (f"is the {BLOCKS_8[4]} (the other green block is the green star, the other cube is the blue cube)"
            in model.image_texts(images)[1])
    model.config.partner_form = "label"
    with pytest.raises(ValueError, match="partner_form.*'named'"):
        PlannerConfig(partner_form="named")
    with pytest.raises(ValueError, match="scene_partners needs scene_text"):
        PlannerConfig(scene_partners=True)
    with pytest.raises(ValueError, match="scene_text_form.*'middle'"):
        PlannerConfig(scene_text_form="middle")
    from lcb_ros.chat_data import FIRST_HOP_FORMS
    from lcb_ros.planner.configuration_planner import SCENE_TEXT_FORMS
    assert SCENE_TEXT_FORMS == tuple(FIRST_HOP_FORMS)     # every planner form has its answer form
    from lcb_ros.chat_data import PARTNER_FORMS as ANSWER_PARTNER_FORMS
    from lcb_ros.planner.configuration_planner import PARTNER_FORMS
    assert PARTNER_FORMS == ANSWER_PARTNER_FORMS           # the config's check and the phrases agree


def test_scene_blocks_lists_the_block_set_before_the_relations(workdir):  # noqa: F811
    """scene_blocks: the scene text names every block of the set once, in colour pairs, between
    the image and the corner relations, so a partner's name is in the prompt to copy."""
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from sim_bridge.constants import BLOCKS_8

    policy, common = _object_planner_settings(workdir)
    with pytest.raises(ValueError, match="scene_text=False"):
        PlannerConfig(scene_blocks=True, **common)
    model = LCBPlanner.build(PlannerConfig(scene_text=True, scene_blocks=True, **common))
    model.load_detector(policy, torch.randn(384))
    (text,) = model.image_texts(torch.rand(1, 3, 24, 32))
    placeholder = model.config.image_placeholder
    assert text.startswith(f"{placeholder}\nBlocks: red moon, red pentagon, blue moon, ")
    listed = text.split("\nBlocks: ")[1].split(".\nScene: ")[0].split(", ")
    assert listed == list(BLOCKS_8)
    assert "is closest to the" in text.split("\nScene: ")[1]


def test_scene_corners_lists_the_blocks_the_sort_task_counts_in_each_corner(workdir):  # noqa: F811
    """scene_corners: after the relations, the prompt says which detected blocks lie in each
    corner, by the sort task's own rule (Sort.block_in_corner), so a sort re-plan can read which
    blocks are placed; "nothing" for an empty corner."""
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.object_tokens import corner_contents_text
    from sim_bridge.constants import BLOCKS_8, CORNERS
    from sim_bridge.tasks.higher import Sort, corner_center

    class Board:       # what Sort.block_in_corner reads of a state
        def __init__(self, blocks):
            self.blocks = blocks

        def xy(self, name):
            return np.asarray(self.blocks[name])

    rng = np.random.default_rng(0)
    corners = list(CORNERS)
    for _ in range(20):
        # each block near a random corner centre, some inside its region and some just outside
        blocks = {n: corner_center(corners[rng.integers(4)]) + rng.normal(0, 0.06, 2) for n in BLOCKS_8}
        text = corner_contents_text(blocks)
        clauses = dict(c.split(": ") for c in text.split("; "))
        assert list(clauses) == corners
        for corner in corners:
            inside = [n for n in BLOCKS_8 if Sort.block_in_corner(Board(blocks), n, corner)]
            assert clauses[corner] == (", ".join(inside) if inside else "nothing")
    assert corner_contents_text({"red moon": corner_center("top right corner")}) == \
        "top left corner: nothing; top right corner: red moon; bottom left corner: nothing; bottom right corner: nothing"

    policy, common = _object_planner_settings(workdir)
    with pytest.raises(ValueError, match="scene_corners needs scene_text.*False"):
        PlannerConfig(scene_corners=True, **common)
    model = LCBPlanner.build(PlannerConfig(scene_text=True, scene_corners=True, **common))
    model.load_detector(policy, torch.randn(384))
    placed = torch.zeros(1, 8, 2)                      # every block at the board centre (normalised 0) ...
    placed[0, 3] = (torch.tensor(corner_center("bottom left corner"), dtype=torch.float32)
                    - policy.aux_mean[:2]) / policy.aux_std[:2]   # ... but the blue cube in a corner
    model.object_tokens.detect = lambda imgs: placed[: len(imgs)]
    (text,) = model.image_texts(torch.rand(1, 3, 24, 32))
    relations, contents = text.split("\nScene: ")[1].split(".\nIn corners: ")
    assert "is closest to the" in relations
    assert contents == ("top left corner: nothing; top right corner: nothing; bottom left corner: blue cube; "
                        "bottom right corner: nothing.")


def test_block_pairs_state_each_blocks_one_partner_per_attribute_in_both_system_prompts():
    """block_pairs: the system prompt of both modes names, per attribute, the partner that the
    partner questions and two-hop answers are trained to say, and nothing changes without it."""
    import random
    import re

    from lcb_ros.chat_data import partner_question_sample
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.configuration_planner import FULL_SYSTEM_PROMPT, SHORT_SYSTEM_PROMPT, block_pairs_sentence
    from sim_bridge.constants import BLOCKS_8

    off, on = PlannerConfig(), PlannerConfig(block_pairs=True)
    assert (off.system_prompt("short"), off.system_prompt("full")) == (SHORT_SYSTEM_PROMPT, FULL_SYSTEM_PROMPT)
    for mode, base in (("short", SHORT_SYSTEM_PROMPT), ("full", FULL_SYSTEM_PROMPT)):
        assert on.system_prompt(mode) == f"{base} {block_pairs_sentence()}"
    for part, attribute in enumerate(("color", "shape")):
        listed = re.search(rf"Blocks of the same {attribute}: ([^.]+)\.", block_pairs_sentence()).group(1)
        pairs = [tuple(p.split(" → ")) for p in listed.split(", ")]
        assert [a for a, _ in pairs] == list(BLOCKS_8)                       # each block first once
        for a, b in pairs:
            answer = partner_question_sample({a: (0.3, 0.0), b: (0.4, 0.0)}, random.Random(0)).conversation[1]
            assert answer["content"] in (f"The {b} has the same {attribute} as the {a}.",
                                         f"The {a} has the same {attribute} as the {b}.")


def test_scene_corners_by_block_names_each_blocks_corner_after_its_name(workdir):  # noqa: F811
    """scene_corners_form="by_block": one clause per block, in the block set's order, with the
    corner region it lies in by the sort task's rule, or "no corner"; the planner's prompt carries
    it in place of the corner-first clause; an unknown form is refused by name."""
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.object_tokens import block_corners_text
    from sim_bridge.constants import BLOCKS_8, SORT_SUCCESS
    from sim_bridge.tasks.higher import corner_center

    centre = corner_center("top right corner")
    just_out = centre + np.array([SORT_SUCCESS + 0.01, 0.0])
    assert block_corners_text({"red moon": centre, "blue cube": just_out}) == \
        "red moon: top right corner; blue cube: no corner"

    policy, common = _object_planner_settings(workdir)
    with pytest.raises(ValueError, match="scene_corners_form.*'by_row'"):
        PlannerConfig(scene_text=True, scene_corners=True, scene_corners_form="by_row", **common)
    model = LCBPlanner.build(PlannerConfig(scene_text=True, scene_corners=True,
                                           scene_corners_form="by_block", **common))
    model.load_detector(policy, torch.randn(384))
    placed = torch.zeros(1, 8, 2)
    placed[0, 3] = (torch.tensor(corner_center("bottom left corner"), dtype=torch.float32)
                    - policy.aux_mean[:2]) / policy.aux_std[:2]   # the blue cube in a corner
    model.object_tokens.detect = lambda imgs: placed[: len(imgs)]
    (text,) = model.image_texts(torch.rand(1, 3, 24, 32))
    clauses = text.split("\nCorner of each block: ")[1].rstrip(".").split("; ")
    assert [c.split(": ")[0] for c in clauses] == list(BLOCKS_8)
    assert [c.split(": ")[1] for c in clauses] == ["no corner"] * 3 + ["bottom left corner"] + ["no corner"] * 4
    assert "In corners:" not in text
