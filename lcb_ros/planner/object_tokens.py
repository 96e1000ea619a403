"""Object tokens: the pushing policy's block detector as a second, pretrained vision tower.

Why: the from-scratch CNN's 2×4 pooled grid cannot say *which* block is nearest a corner, and the
reasoning and sort tasks turn on exactly that. LLaVA gets such perception from a pretrained CLIP;
the analogue here is the policy's block slots, trained on the simulator to put one keypoint on
each block of the 8-block set (`PolicyModel.block_slot_xy`; 0.4 cm mean error on the first
frames of reasoning episodes, and the detected block nearest the task's corner is the task's block
in 40 of 40: `benchmarks/block_detection.py`). The planner keeps a frozen copy of that detector and
turns each detected block into one embedding: MLP([one-hot identity, table xy]) -> LLM space. These
`num_block_slots` embeddings follow the grid's at the `<image>` placeholders.

A second form (`PlannerConfig.object_token_form = "named_geometry"`) writes each block's name in
the prompt before its placeholder and makes the token MLP([detected xy, distances to the four
corners, each block's share of nearness to each corner]): identity reaches the LLM as words it
reads already, and "closest to a corner" becomes one feature near 1 instead of a distance to
work out from xy.

Status: options, not in the shipped planner. Trained so far the LLM has not learnt to read either
form of token; with `PlannerConfig.scene_text` the detector's corner relations are also written
into the prompt as words, which it starts to copy (docs/reasoning.md).

The copy is saved inside the planner checkpoint (`object_tokens.detector.*`), so a planner needs no
policy at run time; its PolicyConfig is `PlannerConfig.detector`.
"""
from __future__ import annotations

import torch
from torch import nn

# The detector is FiLM-conditioned; it is run under this instruction's text embedding.
REFERENCE_INSTRUCTION = "push the red moon to the blue cube"


class ObjectTokens(nn.Module):
    def __init__(self, detector_config: dict, hidden_size: int, form: str = "identity_xy"):
        super().__init__()
        from lcb_ros.policy import PolicyConfig, PolicyModel

        config = PolicyConfig.from_dict(dict(detector_config))
        if not config.num_block_slots:
            raise ValueError(f"the object-token detector needs block slots; its config has "
                             f"num_block_slots={config.num_block_slots!r}")
        self.detector = PolicyModel(config).requires_grad_(False)
        self.num_slots = config.num_block_slots
        self.register_buffer("reference_latent", torch.zeros(config.latent_dim))
        self.register_buffer("identity", torch.eye(self.num_slots))
        self.form = form
        self.register_buffer("corners", _corners_xy(), persistent=False)       # (4, 2) metres
        features = self.num_slots + 2 if form == "identity_xy" else 2 + 2 * len(self.corners)
        self.embed = nn.Sequential(nn.Linear(features, hidden_size), nn.GELU(),
                                   nn.Linear(hidden_size, hidden_size))
        # zero output at first: added to a trained planner, the new tokens start out inert
        nn.init.zeros_(self.embed[2].weight)
        nn.init.zeros_(self.embed[2].bias)

    def train(self, mode: bool = True):
        super().train(mode)
        self.detector.eval()   # frozen, always the run-time detector
        return self

    @torch.no_grad()
    def load_detector(self, policy, reference_latent: torch.Tensor) -> None:
        """Copy a trained policy's weights into the detector and set its conditioning latent."""
        self.detector.load_state_dict(policy.state_dict())
        self.reference_latent.copy_(torch.as_tensor(reference_latent, dtype=torch.float32).reshape(-1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] at the planner's size -> (B, S, hidden)."""
        return self.embed(self.features(self.detect(images)))                 # (B, S, hidden)

    @torch.no_grad()
    def detect(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] -> (B, S, 2) where the detector puts each block (normalised)."""
        rgb = images.float().permute(0, 2, 3, 1) * 255.0                      # (B, H, W, 3)
        latent = self.reference_latent.expand(len(images), -1)                # (B, latent_dim)
        return self.detector.block_slot_xy(rgb, latent)                        # (B, S, 2)

    @torch.no_grad()
    def table_xy(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] -> (B, S, 2) table xy in metres where the detector puts each block."""
        return self._metres(self.detect(images))

    def _metres(self, slots: torch.Tensor) -> torch.Tensor:
        d = self.detector
        return slots * d.aux_std[:2] + d.aux_mean[:2]                          # (B, S, 2) metres

    @torch.no_grad()
    def corner_relations(self, xy: torch.Tensor, form: str = "block_first", partners: bool = False,
                         partner_rng=None, partner_form: str = "label") -> list[str]:
        """Per board (xy: table_xy's (B, S, 2) metres), which detected block is closest to each board
        corner, as one clause per corner in chat_data.FIRST_HOP_FORMS[form]: "the red moon is closest to the top left corner; ..."
        (PlannerConfig.scene_text, scene_text_form). With `partners` each clause ends with the
        block's partners in the set: "... (same color: red pentagon, same shape: blue moon)", in that
        order, or in an order drawn per clause from `partner_rng` (a random.Random; training's
        ChatDataConfig.shuffle_partners), each said in chat_data.partner_phrase's `partner_form`."""
        from lcb_ros.chat_data import FIRST_HOP_FORMS, partner_of, partner_phrase
        from sim_bridge.constants import BLOCKS_8, CORNERS

        def clause(block: str, corner: str) -> str:
            text = FIRST_HOP_FORMS[form].format(block=block, corner=corner)
            if partners:
                order = partner_rng.sample(PARTNER_ORDER, 2) if partner_rng is not None else PARTNER_ORDER
                text += " (" + ", ".join(partner_phrase(block, a, partner_of(block, a, BLOCKS_8), partner_form)
                                         for a in order) + ")"
            return text

        closest = torch.cdist(xy, self.corners.expand(len(xy), -1, -1)).argmin(1)   # (B, 4) slot per corner
        names = sorted(CORNERS)
        return ["; ".join(clause(BLOCKS_8[int(i)], names[k]) for k, i in enumerate(row))
                for row in closest]

    @staticmethod
    def corner_contents(xy: torch.Tensor, form: str = "by_corner") -> list[str]:
        """Per board (xy: table_xy's (B, S, 2) metres), the scene_corners clause of the detected
        blocks in PlannerConfig.scene_corners_form: corner_contents_text ("In corners: ...") or
        block_corners_text ("Corner of each block: ...")."""
        from sim_bridge.constants import BLOCKS_8

        boards = [dict(zip(BLOCKS_8, row.tolist())) for row in xy.cpu()]
        if form == "by_block":
            return [f"Corner of each block: {block_corners_text(b)}" for b in boards]
        return [f"In corners: {corner_contents_text(b)}" for b in boards]

    def features(self, slots: torch.Tensor) -> torch.Tensor:
        """Detected slots (B, S, 2), normalised -> what the embedding MLP reads (B, S, F)."""
        if self.form == "identity_xy":
            return torch.cat([self.identity.expand(len(slots), -1, -1), slots], -1)   # (B, S, S + 2)
        xy = self._metres(slots)                                                # (B, S, 2) metres
        to_corners = torch.cdist(xy, self.corners.expand(len(xy), -1, -1))      # (B, S, 4) metres
        # each block's share of nearness to each corner among the blocks: the relation "closest to
        # the corner" as a feature near 1, where raw distances differ by a few hundredths
        nearness = torch.softmax(-to_corners / NEARNESS_SCALE, dim=1)           # (B, S, 4)
        return torch.cat([slots, to_corners / GEOMETRY_SCALE, nearness], -1)    # (B, S, 10)


PARTNER_ORDER = ("color", "shape")   # the scene text's partner order at inference
GEOMETRY_SCALE = 0.3    # metres: the board is 0.45 x 0.61 m
NEARNESS_SCALE = 0.02   # metres: the reasoning task's closest block leads the next by >= 3 cm


def corner_contents_text(blocks: dict) -> str:
    """Which blocks ({name: table xy in metres}) lie in each corner's sort region, one clause per
    corner in the order of sim_bridge.constants.CORNERS, blocks in the given order: "top left
    corner: red moon, red cube; top right corner: nothing; ...". A block is in a corner's region
    when the sort task would count it there (within SORT_SUCCESS of the corner centre)."""
    from lcb_ros.sort_checks import in_corner
    from sim_bridge.constants import CORNERS

    clauses = []
    for corner in CORNERS:
        inside = [n for n, xy in blocks.items() if in_corner(xy, corner)]
        clauses.append(f"{corner}: {', '.join(inside) if inside else 'nothing'}")
    return "; ".join(clauses)


def block_corners_text(blocks: dict) -> str:
    """The sort region each block ({name: table xy in metres}) lies in, in the given order, by the
    rule of corner_contents_text: "red moon: top left corner; red pentagon: no corner; ...". The
    block-first form puts a block's state right after its name, so a sort check that names the
    block can copy it, where the corner-first form makes "not in" the absence of a name."""
    from lcb_ros.sort_checks import region_of

    return "; ".join(f"{name}: {region_of(xy)}" for name, xy in blocks.items())


def _corners_xy() -> torch.Tensor:
    from sim_bridge.constants import CORNERS

    return torch.tensor([CORNERS[name] for name in sorted(CORNERS)], dtype=torch.float32)
