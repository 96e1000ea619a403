"""PlannerConfig: everything that defines an LCB planner f_φ (saved as config.json)."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .tokens import IMAGE_TOKEN

# Style of the answer is chosen by the system prompt, so the same model serves both inference
# modes: "short" answers confirm in a few tokens ("Sure, <ACT>."), "full" ones say the step first.
SHORT_SYSTEM_PROMPT = ("You are a helpful assistant that also controls a robot pushing blocks on a "
                       "table. Confirm robot commands briefly.")
FULL_SYSTEM_PROMPT = ("You are a helpful assistant that also controls a robot pushing blocks on a "
                      "table. Say what the robot will do before acting.")
MODES = ("short", "full")
OBJECT_TOKEN_FORMS = ("identity_xy", "named_geometry")
ADAPTER_DTYPES = ("float32", "float16")
SCENE_TEXT_FORMS = ("block_first", "corner_first")   # chat_data.FIRST_HOP_FORMS' keys
PARTNER_FORMS = ("label", "value", "keyed")          # chat_data.PARTNER_FORMS
SCENE_CORNERS_FORMS = ("by_corner", "by_block")      # object_tokens.corner_contents
SORT_CHECK_FORMS = ("verdict", "copy", "copy_left", "copy_left_all", "copy_all")  # sort_checks
# The longest checked sort reply (four colour groups; lcb_ros.sort_checks) with the default LLM's
# tokenizer is 83 tokens; with sort_check_form="copy" ("red moon: top left corner" per block) 105;
# with "copy_left" (also "Left: ..." after each group) 126; with "copy_left_all" (every group
# checked, each with blocks left) 139; with "copy_all" (every group's checks, "Left:" up to the
# first group with a block left) 126 (tests/test_sort_checks.py, over every colour order and
# corner map). Decoding stops at <ACT>, so a budget costs only when it is used.
SORT_CHECK_NEW_TOKENS = {"verdict": 96, "copy": 128, "copy_left": 144,   # max_new_tokens, per form
                         "copy_left_all": 152, "copy_all": 144}


def block_pairs_sentence() -> str:
    """"Blocks of the same color: red moon → red pentagon, red pentagon → red moon, ... Blocks of the
    same shape: red moon → blue moon, ..." over the 8-block set, in the set's order. Each block
    comes first once per attribute, so its partner is the name that follows it (a copy, whichever
    of the two the reply has just named)."""
    from lcb_ros.chat_data import partner_of
    from sim_bridge.constants import BLOCKS_8

    return " ".join(f"Blocks of the same {attribute}: "
                    + ", ".join(f"{a} → {partner_of(a, attribute, BLOCKS_8)}" for a in BLOCKS_8) + "."
                    for attribute in ("color", "shape"))


@dataclass
class PlannerConfig:
    llm: str = "smollm2-135m-instruct"
    """Base LLM: the packaged SmolLM2 GGUF (converted once to a cache) or a local HF directory."""
    latent_dim: int = 384
    """Size of z_ACT: the policy's conditioning space (the text encoder's 384-d)."""
    image_width: int = 160
    """Planner image input width in pixels; camera frames are area-resized to this."""
    image_height: int = 90
    """Planner image input height in pixels."""
    vision_channels: tuple = (16, 32, 64)
    """Channels of the stride-2 conv stages of the from-scratch vision encoder."""
    image_grid: tuple = (2, 4)
    """(rows, cols) of pooled image features; rows*cols image embeddings are spliced in."""
    lora_r: int = 8
    """LoRA rank."""
    lora_alpha: int = 16
    """LoRA scaling numerator (scale = alpha / r)."""
    lora_dropout: float = 0.0
    """LoRA dropout during training."""
    lora_targets: tuple = ("q_proj", "v_proj")
    """Names of the linear modules LoRA adapts."""
    short_system_prompt: str = SHORT_SYSTEM_PROMPT
    """System prompt of mode 'short' (cached prefix)."""
    full_system_prompt: str = FULL_SYSTEM_PROMPT
    """System prompt of mode 'full' (cached prefix)."""
    short_draft: str = "Sure, <ACT>."
    """Reply that mode 'short' verifies in the same forward as the prompt (speculative draft)."""
    max_prompt_tokens: int = 384
    """Longest accepted prompt (system + conversation + image tokens); longer raises."""
    max_new_tokens: int = 64
    """Decoding budget of a reply."""
    interface: str = "act"
    """'act': LCB (the reply carries <ACT>, z_ACT is the latent); 'language': the paper's baseline
    that replies with the low-level instruction as text (no latent; the text encoder embeds it)."""
    normalize_latent: bool = True
    """L2-normalise z_ACT: the policy was trained on unit-norm text embeddings."""
    inference_dtype: str = "float32"
    """dtype of the merged LLM at inference: float32 or bfloat16."""
    adapter_dtype: str = "float32"
    """dtype the LoRA weights are stored in (adapter/adapter_model.safetensors): float32, or float16
    for half the bytes (a wide adapter's 19.6 MB becomes 9.8 MB). They are read back into the
    model's dtype, so float16 rounds each weight once when saved: a float16 checkpoint loads to the
    same outputs every time, not to the float32 model it was saved from."""
    object_tokens: bool = False
    """Also splice one embedding per block from a frozen copy of a pushing policy's block detector
    (planner/object_tokens.py) after the grid's; the detector's PolicyConfig is `detector`."""
    detector: dict = field(default_factory=dict)
    """PolicyConfig (as a dict) of the object-token detector; set by `lcb train lcb` from its policy."""
    object_token_form: str = "identity_xy"
    """What an object token is. 'identity_xy': MLP([one-hot block identity, detected xy]) at a bare
    placeholder. 'named_geometry': the block's name is written in the prompt before its placeholder
    ("red moon <image>, ...") and the token is MLP([detected xy, distances to the four corners]),
    so the LLM reads identity as words and copies names it already knows."""
    scene_text: bool = False
    """Also write what the object-token detector finds on the frame into the prompt, after the image:
    "Scene: the red moon is closest to the top left corner; ..." (one clause per board corner). The
    LLM reads the relation as text; it does not learn it from the image tokens (see
    docs/reasoning.md). Needs object_tokens."""
    scene_text_form: str = "block_first"
    """How the scene text says each relation (chat_data.FIRST_HOP_FORMS): "block_first" ("the red
    moon is closest to the top left corner") or "corner_first" ("the block closest to the top left
    corner is the red moon"). Training states the first hop of its answers the same way."""
    scene_partners: bool = False
    """Also end each scene-text clause with the block's partners in the 8-block set: "... is the red
    moon (same color: red pentagon, same shape: blue moon)". Knowledge put where the first hop is
    read, so the reasoning task's second hop is a copy from a few tokens after it (docs/reasoning.md:
    the trained planners did not read the same pairs from the system prompt). Needs scene_text."""
    partner_form: str = "label"
    """How scene_partners' clauses and the two-hop answers training writes name a partner
    (chat_data.PARTNER_FORMS): "label" ("(same color: red pentagon, same shape: blue moon)") or
    "value" ("(the other red block is the red pentagon, the other moon is the blue moon)"), whose
    answers repeat the phrase ("Of the same shape, the other moon is the blue moon"), so the
    partner is copied from after it instead of looked up by the label that matches the request;
    or "keyed": the label clauses, and answers that name the attribute and the block just before
    the partner ("The block of the same shape as the red moon is the blue moon") (docs/reasoning.md)."""
    scene_blocks: bool = False
    """Also name the board's block set in the scene text: "Blocks: red moon, red pentagon, ...". The
    set is fixed (sim_bridge.constants.BLOCKS_8, listed in colour pairs), so this is knowledge, not
    perception: it lets the LLM copy a same-colour or same-shape partner's name from the prompt
    instead of recalling it. Needs scene_text."""
    scene_corners: bool = False
    """Also say which detected blocks lie in each corner's sort region (within the sort task's
    success distance of its corner centre): "In corners: top left corner: red moon, red cube; top
    right corner: nothing; ...". What a sort re-plan turns on (which blocks are placed, which are
    left), in words, as scene_text gives the reasoning task its first hop. Needs scene_text."""
    scene_corners_form: str = "by_corner"
    """How scene_corners says it: "by_corner", a clause per corner listing its blocks ("In corners:
    top left corner: red moon; top right corner: nothing; ..."), or "by_block", a clause per block
    in the block set's order with its corner ("Corner of each block: red moon: top left corner; red
    pentagon: no corner; ..."), so that a sort check copies the state from after the block's name
    (object_tokens.block_corners_text)."""
    sort_checks: bool = False
    """Train full-mode sort replies to check the board before the step: each colour group in the
    request's order, block by block, as the "In corners:" clause says ("Blue blocks to the top
    left corner: blue moon in, blue cube not in. So I will push the blue cube to the top left
    corner <ACT>."; lcb_ros.sort_checks). Needs scene_corners, and max_new_tokens of at least
    SORT_CHECK_NEW_TOKENS["verdict"] for the longest, four-group reply."""
    sort_check_form: str = "verdict"
    """How each check of sort_checks states a block: "verdict", in or not in its group's corner
    ("red moon in, red pentagon not in"), or "copy", the block's clause of the by_block scene text
    verbatim ("red moon: top left corner, red pentagon: no corner"), a copy from after the block's
    name in the prompt, where a verdict must also be computed; the step is the first block whose
    corner is not its group's (lcb_ros.sort_checks); or "copy_left", the copy form with each
    group's verdict after its checks ("Left: red pentagon." / "Left: none."), so the step copies
    the first name of the last "Left:" sentence rather than deciding across the checks; or
    "copy_left_all", copy_left through every group rather than up to the first with a block left,
    so the copied clauses are not mostly the group's own corner, and the step copies the first
    "Left:" that is not "none"; or "copy_all", every group's checks with copy_left's "Left:"
    sentences (up to the first group with a block left), so the step copies the last "Left:". The copy
    forms need scene_corners_form "by_block"; each form needs max_new_tokens of at least
    SORT_CHECK_NEW_TOKENS[form]."""
    sort_previous_step: bool = True
    """Sort re-plans carry the previous step in the user turn, as the paper's long-horizon requests
    do. False asks every sort re-plan as the first one, in training and at run time
    (chat_data.request_message): a checked reply reads the step from the board, and with the
    previous step to lean on, R26's wrong sort steps repeated it in 20 of 41 re-plans
    (docs/results.md, "Sort")."""
    block_pairs: bool = False
    """Also state in both system prompts each block's partner of the same colour and of the same
    shape in the 8-block set (block_pairs_sentence). Knowledge, like scene_blocks, but with the
    shape partners written out, which the colour-ordered block list leaves for the LLM to recall.
    The system prompt is a cached prefix, so this costs nothing per plan."""

    def __post_init__(self):
        self.vision_channels = tuple(int(c) for c in self.vision_channels)
        self.image_grid = tuple(int(g) for g in self.image_grid)
        self.lora_targets = tuple(self.lora_targets)
        if not isinstance(self.llm, str) or not self.llm:
            raise ValueError(f"llm must be a non-empty name or path, got {self.llm!r}")
        for name in ("latent_dim", "image_width", "image_height", "lora_r", "lora_alpha",
                     "max_prompt_tokens", "max_new_tokens"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.image_width < 16 or self.image_height < 16:
            raise ValueError(f"image size must be at least 16x16, got {self.image_width}x{self.image_height}")
        if not self.vision_channels or min(self.vision_channels) <= 0:
            raise ValueError(f"vision_channels must be positive ints, got {self.vision_channels!r}")
        if len(self.image_grid) != 2 or min(self.image_grid) <= 0:
            raise ValueError(f"image_grid must be (rows, cols) > 0, got {self.image_grid!r}")
        if not 0.0 <= self.lora_dropout < 1.0:
            raise ValueError(f"lora_dropout must be in [0, 1), got {self.lora_dropout!r}")
        if not self.lora_targets:
            raise ValueError(f"lora_targets must name at least one module, got {self.lora_targets!r}")
        if "<ACT>" not in self.short_draft:
            raise ValueError(f"short_draft must contain <ACT>, got {self.short_draft!r}")
        if self.interface not in ("act", "language"):
            raise ValueError(f"interface must be 'act' or 'language', got {self.interface!r}")
        if self.adapter_dtype not in ADAPTER_DTYPES:
            raise ValueError(f"adapter_dtype must be one of {ADAPTER_DTYPES}, got {self.adapter_dtype!r}")
        if self.inference_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"inference_dtype must be float32 or bfloat16, got {self.inference_dtype!r}")
        self.detector = dict(self.detector or {})
        if self.object_token_form not in OBJECT_TOKEN_FORMS:
            raise ValueError(f"object_token_form must be one of {OBJECT_TOKEN_FORMS}, got {self.object_token_form!r}")
        if self.scene_text and not self.object_tokens:
            raise ValueError("scene_text needs object_tokens (their detector finds the blocks), got "
                             f"object_tokens={self.object_tokens!r}")
        if self.scene_text_form not in SCENE_TEXT_FORMS:
            raise ValueError(f"scene_text_form must be one of {SCENE_TEXT_FORMS}, got {self.scene_text_form!r}")
        if self.partner_form not in PARTNER_FORMS:
            raise ValueError(f"partner_form must be one of {PARTNER_FORMS}, got {self.partner_form!r}")
        if self.scene_partners and not self.scene_text:
            raise ValueError(f"scene_partners needs scene_text (it extends the scene text), got scene_text={self.scene_text!r}")
        if self.scene_blocks and not self.scene_text:
            raise ValueError(f"scene_blocks needs scene_text (it extends the scene text), got scene_text={self.scene_text!r}")
        if self.scene_corners and not self.scene_text:
            raise ValueError(f"scene_corners needs scene_text (it extends the scene text), got scene_text={self.scene_text!r}")
        if self.scene_corners_form not in SCENE_CORNERS_FORMS:
            raise ValueError(f"scene_corners_form must be one of {SCENE_CORNERS_FORMS}, got {self.scene_corners_form!r}")
        if self.sort_checks and not self.scene_corners:
            raise ValueError(f"sort_checks needs scene_corners (its checks read them), got scene_corners={self.scene_corners!r}")
        if self.sort_check_form not in SORT_CHECK_FORMS:
            raise ValueError(f"sort_check_form must be one of {SORT_CHECK_FORMS}, got {self.sort_check_form!r}")
        if self.sort_checks and self.sort_check_form != "verdict" and self.scene_corners_form != "by_block":
            raise ValueError(f"sort_check_form {self.sort_check_form!r} copies the by_block scene clauses: it needs "
                             f"scene_corners_form 'by_block', got {self.scene_corners_form!r}")
        if self.sort_checks and self.max_new_tokens < SORT_CHECK_NEW_TOKENS[self.sort_check_form]:
            raise ValueError(f"sort_check_form {self.sort_check_form!r} needs max_new_tokens >= "
                             f"{SORT_CHECK_NEW_TOKENS[self.sort_check_form]} (its four-group reply), "
                             f"got {self.max_new_tokens!r}")
        if self.object_tokens:
            if not self.detector.get("num_block_slots"):
                raise ValueError(f"object_tokens needs a detector config with block slots, got detector "
                                 f"num_block_slots={self.detector.get('num_block_slots')!r}")
            dh, dw = self.detector.get("image_height"), self.detector.get("image_width")
            if not dh or not dw or self.image_height % dh or self.image_width % dw \
                    or self.image_height // dh != self.image_width // dw:
                raise ValueError(f"the planner's {self.image_width}x{self.image_height} images must be an integer "
                                 f"multiple of the detector's {dw}x{dh}")

    @property
    def num_image_tokens(self) -> int:
        objects = int(self.detector["num_block_slots"]) if self.object_tokens else 0
        return self.image_grid[0] * self.image_grid[1] + objects

    @property
    def image_placeholder(self) -> str:
        """The text that stands for the image in the prompt; its `<image>` tokens take the grid's
        embeddings, then the objects', in order."""
        grid = IMAGE_TOKEN * (self.image_grid[0] * self.image_grid[1])
        if not self.object_tokens:
            return grid
        if self.object_token_form == "identity_xy":
            return grid + IMAGE_TOKEN * int(self.detector["num_block_slots"])
        from sim_bridge.constants import BLOCKS_8

        names = BLOCKS_8[: int(self.detector["num_block_slots"])]
        return grid + "\nBlocks: " + ", ".join(f"{n} {IMAGE_TOKEN}" for n in names) + "."

    def system_prompt(self, mode: str) -> str:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        prompt = self.short_system_prompt if mode == "short" else self.full_system_prompt
        return f"{prompt} {block_pairs_sentence()}" if self.block_pairs else prompt

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "PlannerConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown PlannerConfig fields {unknown}")
        return cls(**data)

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: Path) -> "PlannerConfig":
        return cls.from_dict(json.loads(Path(path).read_text()))
