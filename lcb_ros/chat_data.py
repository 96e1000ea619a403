"""Chat data for the LCB planner: demonstrations -> conversations, in the paper's template forms.

Forms (every one is produced; `ChatSample.form` names it):
  question      a question wrapping the low-level instruction ("Can you {i}?", "Please {i}.", ...),
                answered short ("Sure, <ACT>.") under the short system prompt, or detailed
                ("I will {i} <ACT>.") under the full one
  explain_first the same question followed by a request to explain first (≈20 % of samples), always
                answered in the detailed form
  reasoning     the abstract goal (family "reasoning") answered with the concrete step; in the
                detailed form the answer says the first hop too ("The red moon is closest to the
                top left corner, so I will push the red moon to the red pentagon <ACT>."), and
                later frames carry the previous step as context like long-horizon ones
  long_horizon  the high-level request plus the previous sub-goal as context, answered per stage
                (start / regular / transition / stop; "stop" has no <ACT>)
  replay        general prompts with the base model's own answers (no <ACT>), so chat survives
The answer style goes with the system prompt (see planner.configuration_planner): the same model
serves the short and the full inference modes.
"""
from __future__ import annotations

import random
import re
from dataclasses import dataclass, field
from importlib import resources

from lcb_ros.planner.tokens import ACT_TOKEN

QUESTION_TEMPLATES = (
    "Can you control the robot to {i}?",
    "Can you {i}?",
    "Please {i}.",
    "Given the current observation, how can you {i}?",
    "Could you {i}?",
    "{I}.",
)
EXPLAIN_OPENERS = ("", "first, ", "please, ")
EXPLAIN_VERBS = ("explain", "verbalize")
EXPLAIN_OBJECTS = ("how you would accomplish this task", "the desired action", "the next step you are going to do")
EXPLAIN_TIMINGS = ("before acting", "prior to acting")
# Weighted so that greedy decoding under the short prompt reliably starts with the canonical draft.
SHORT_ANSWERS = (("Sure, <ACT>.", 0.6), ("<ACT>.", 0.2), ("Let's move the robot <ACT>.", 0.2))
DETAILED_ANSWERS = ("I will {i} <ACT>.", "Sure, I will {i} <ACT>.", "I should {i} <ACT>.")
LONG_HORIZON_ANSWERS = {
    "start": "First, I will {i} <ACT>.",
    "regular": "I will keep going: {i} <ACT>.",
    "transition": "That step is done. Next, I will {i} <ACT>.",
    "stop": "The task is complete.",
}
STAGES = tuple(LONG_HORIZON_ANSWERS)
LONG_HORIZON_FAMILIES = ("sort",)
REASONING_FAMILIES = ("reasoning",)
# How a sentence says which block is closest to a corner: in the planner's scene text
# (PlannerConfig.scene_text_form) and in the answers that state the first hop. "corner_first" puts
# the corner, which the request names, before the block, so the LLM copies the block that follows
# the matching corner in its prompt instead of recalling it before the corner is written.
FIRST_HOP_FORMS = {"block_first": "the {block} is closest to the {corner}",
                   "corner_first": "the block closest to the {corner} is the {block}"}
REASONING_ANSWER = "{hop1}, so I will {i} <ACT>."
REASONING_TWO_HOP_ANSWER = "{hop1}. {hop2}, so I will {i} <ACT>."
# How a partner is said (PlannerConfig.partner_form), in the scene text's clauses and in the
# second hop of answers. "value" names the word the two blocks share ("the other moon is the red
# moon"), so the answer's second hop repeats a phrase of its own clause and the partner is a copy
# of the words that follow it there, where "label" ("same shape: red moon") leaves the reply to
# find the label that matches the request (docs/reasoning.md). "keyed" keeps the label clauses and
# puts both keys of the lookup, the attribute and the block, right before the partner in the answer
# ("The block of the same shape as the red moon is the blue moon"), in the order the partner
# questions' answers put them.
PARTNER_FORMS = ("label", "value", "keyed")
ATTRIBUTE_PART = {"color": 0, "shape": 1}   # which word of a block's name ("red moon") the attribute is


@dataclass
class ChatDataConfig:
    """How demonstrations become conversations."""

    explain_first_prob: float = 0.2
    """Share of actionable samples in the explain-first form (the paper's ≈20 %)."""
    short_prob: float = 0.5
    """Share of the remaining actionable samples in short style (short system prompt + short answer)."""
    scene_question_prob: float = 0.0
    """Share of pushing samples replaced by a question about the frame itself ("Which block is
    closest to the top left corner?"), answered from the simulator's block positions: it teaches
    the planner to read where each block is (the first hop of the reasoning task)."""
    partner_question_prob: float = 0.0
    """Share of pushing samples replaced by "Which block has the same shape as the red moon?",
    answered from the board's block names ("The blue moon has the same shape as the red moon."):
    the second hop of the reasoning task, which is knowledge of the names, not perception."""
    reasoning_hops: int = 1
    """What a detailed reasoning answer says before the step: 1 = the first hop ("The red moon is
    closest to the top left corner, so I will ..."); 2 = both ("... The other block of the same
    shape is the blue moon, so I will ..."), when the demonstration's goal names them."""
    shuffle_partners: bool = False
    """Training only, with PlannerConfig.scene_partners: each scene-text clause lists its two
    partners in a random order (drawn per clause and step), so the reply must find the partner by
    its label ("same shape:") and cannot copy whichever name comes first. Inference keeps the
    fixed order (color, shape)."""
    partner_form: str = "label"
    """How two-hop answers state the second hop (PARTNER_FORMS): "The other block of the same
    shape is the blue moon"; with "value", "Of the same shape, the other moon is the blue moon";
    with "keyed", "The block of the same shape as the red moon is the blue moon".
    Training takes it from the planner's partner_form, so answers and scene text say it the same way."""
    replan_every: int = 40
    """Long-horizon samples are asked as a re-plan every this many steps asks them (`lcb eval
    --replan-every`, the runtime's LLM update period): the previous step is the demonstration's
    sub-goal this many steps before the frame, none in the first period (answered in the start
    form), and the stage follows: "transition" when that sub-goal differs from the frame's. With 1,
    the frame before's: the sub-goal then changes on one frame of each, and a planner trained so
    never answered the first re-plan with a step (docs/results.md, "Sort")."""
    sort_checks: bool = False
    """Full-mode sort answers check each colour group against the board before the step
    (lcb_ros.sort_checks; needs the demonstrations' block positions). Training takes it from the
    planner's sort_checks, whose scene text has the "In corners:" clause the checks read."""
    sort_check_form: str = "verdict"
    """How a check states a block (PlannerConfig's SORT_CHECK_FORMS): "verdict" ("red moon in"),
    "copy" ("red moon: top left corner"), "copy_left" (the copy, and "Left: red pentagon." after
    each group), "copy_left_all" (copy_left through every group), or "copy_all" (every group's
    checks, "Left:" up to the first group with a block left). Training takes it from the planner's
    sort_check_form."""
    sort_previous_step: bool = True
    """Sort re-plans show the previous step (False: asked as the first re-plan is). Training takes
    it from the planner's sort_previous_step, as request_message does at run time."""
    first_hop_form: str = "block_first"
    """How answers state the first hop (FIRST_HOP_FORMS): "The red moon is closest to the top left
    corner" or "The block closest to the top left corner is the red moon". Training takes it from
    the planner's scene_text_form, so answers and scene text say it the same way."""

    def __post_init__(self):
        for name in ("explain_first_prob", "short_prob", "scene_question_prob", "partner_question_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if not isinstance(self.replan_every, int) or self.replan_every < 1:
            raise ValueError(f"replan_every must be an int >= 1, got {self.replan_every!r}")
        if self.reasoning_hops not in (1, 2):
            raise ValueError(f"reasoning_hops must be 1 or 2, got {self.reasoning_hops!r}")
        if self.first_hop_form not in FIRST_HOP_FORMS:
            raise ValueError(f"first_hop_form must be one of {tuple(FIRST_HOP_FORMS)}, got {self.first_hop_form!r}")
        if self.partner_form not in PARTNER_FORMS:
            raise ValueError(f"partner_form must be one of {PARTNER_FORMS}, got {self.partner_form!r}")


@dataclass
class ChatSample:
    conversation: list            # [{"role", "content"}...], ends with the assistant turn to learn
    mode: str                     # "short" | "full": which system prompt
    form: str                     # question | explain_first | reasoning | long_horizon:<stage> | replay
    target: str | None = None     # ground-truth low-level instruction (CLIP/policy target), None = no act
    meta: dict = field(default_factory=dict)

    @property
    def actionable(self) -> bool:
        return ACT_TOKEN in self.conversation[-1]["content"]


def _check_text(name: str, text) -> str:
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{name} must be non-empty text, got {text!r}")
    return text.strip().rstrip(".")


def question(instruction: str, template: str) -> str:
    i = _check_text("instruction", instruction)
    return template.format(i=i, I=i[0].upper() + i[1:])


def explain_first_phrases() -> list[str]:
    """Every explain-first follow-up the templates can build."""
    out = []
    for opener in EXPLAIN_OPENERS:
        for verb in EXPLAIN_VERBS:
            for obj in EXPLAIN_OBJECTS:
                for timing in EXPLAIN_TIMINGS:
                    for timing_first in (False, True):
                        text = f"{opener}{timing}, {verb} {obj}." if timing_first else f"{opener}{verb} {obj} {timing}."
                        out.append(text[0].upper() + text[1:])
    return out


def short_answer(rng: random.Random) -> str:
    texts, weights = zip(*SHORT_ANSWERS)
    return rng.choices(texts, weights)[0]


def detailed_answer(instruction: str, rng: random.Random) -> str:
    return rng.choice(DETAILED_ANSWERS).format(i=_check_text("instruction", instruction))


def long_horizon_user_message(instruction: str, previous: str | None) -> str:
    """The user turn of a long-horizon or reasoning request (the instruction, then the previous step
    if any); the planner node builds it the same way."""
    text = _check_text("instruction", instruction) + "."
    text = text[0].upper() + text[1:]
    if previous:
        text += f" The previous step was: {_check_text('previous', previous)}."
    return text


def replan_user_message(instruction: str, previous: str | None, mode: str) -> str:
    """The user turn of a training re-plan, as inference asks it: a short reply states no step, so
    request_message sends a short-mode re-plan without one, and the image alone must say which
    step is current."""
    return long_horizon_user_message(instruction, None if mode == "short" else previous)


def step_from_reply(reply: str | None) -> str | None:
    """The sub-goal a detailed reply states ("... I will {i} <ACT>."), or None (short replies)."""
    if not reply:
        return None
    m = re.search(r"I will (?:keep going: )?(.+?)\s*<ACT>", reply)
    return m.group(1).strip().rstrip(".") if m else None


def request_message(family: str | None, instruction: str, previous_reply: str | None = None,
                    template: str = "Can you {i}?", previous_step: str | None = None,
                    sort_previous_step: bool = True) -> str:
    """The user turn the planner gets at inference, built the way the training data builds it: a
    bare instruction phrase in the question `template`, a request already worded as a sentence
    (a user's question, a paraphrase) as it is.

    planner_node and in-process evaluation both call this, so the two see identical prompts.
    Long-horizon requests carry the previous step, read from the planner's own last reply, or given
    as `previous_step` (the language baseline, whose reply is the step itself); sort requests only
    with `sort_previous_step` (the planner config's field of that name, which its training used).
    """
    if family == "sort" and not sort_previous_step:
        return long_horizon_user_message(instruction, None)
    if family in LONG_HORIZON_FAMILIES or family in REASONING_FAMILIES:
        return long_horizon_user_message(instruction, previous_step or step_from_reply(previous_reply))
    if is_sentence(instruction):
        _check_text("instruction", instruction)
        return instruction.strip()
    return question(instruction, template)


def is_sentence(text: str) -> bool:
    """Is `text` worded as a whole request ("Could you nudge the red moon left?", "Move the blue
    cube clear of the others.")? Such a request goes to the planner as written; the simulator's
    instructions are bare phrases ("push the red moon to the blue cube"), which the question
    template wraps. Wrapping a whole sentence would garble it ("Can you Could you ...??")."""
    return text.rstrip()[-1:] in (".", "?", "!")


def actionable_sample(request: str, low_level: str, rng: random.Random, config: ChatDataConfig,
                      form: str = "question", templates=QUESTION_TEMPLATES) -> ChatSample:
    """`request` is what the user wants (the instruction itself, or an abstract goal);
    `low_level` the concrete step the policy executes."""
    _check_text("low_level", low_level)
    user = question(request, rng.choice(templates))
    if rng.random() < config.explain_first_prob:
        user = f"{user} {rng.choice(explain_first_phrases())}"
        return ChatSample([{"role": "user", "content": user},
                           {"role": "assistant", "content": detailed_answer(low_level, rng)}],
                          rng.choice(("short", "full")), "explain_first", low_level.strip().rstrip("."))
    mode = "short" if rng.random() < config.short_prob else "full"
    answer = short_answer(rng) if mode == "short" else detailed_answer(low_level, rng)
    return ChatSample([{"role": "user", "content": user}, {"role": "assistant", "content": answer}],
                      mode, form, low_level.strip().rstrip("."))


def long_horizon_sample(instruction: str, low_level: str, stage: str, previous: str | None,
                        rng: random.Random, config: ChatDataConfig, full_answer: str | None = None) -> ChatSample:
    """full_answer: the detailed answer in place of the stage's template (a checked sort reply)."""
    if stage not in STAGES:
        raise ValueError(f"stage must be one of {STAGES}, got {stage!r}")
    mode = "short" if rng.random() < config.short_prob else "full"
    user = replan_user_message(instruction, None if stage == "start" else previous, mode)
    if stage == "stop":
        return ChatSample([{"role": "user", "content": user},
                           {"role": "assistant", "content": LONG_HORIZON_ANSWERS["stop"]}], mode, "long_horizon:stop")
    if mode == "short":
        answer = short_answer(rng)
    else:
        answer = full_answer or LONG_HORIZON_ANSWERS[stage].format(i=_check_text("low_level", low_level))
    return ChatSample([{"role": "user", "content": user}, {"role": "assistant", "content": answer}],
                      mode, f"long_horizon:{stage}", low_level.strip().rstrip("."))


def _checked_sort_answer(episode, t: int, low: str, form: str = "verdict") -> str | None:
    import numpy as np

    from lcb_ros.sort_checks import checked_sort_reply
    from sim_bridge.constants import BLOCKS_8

    if episode.family != "sort":
        return None
    if getattr(episode, "blocks_xy", None) is None:
        raise ValueError(f"sort_checks needs block positions; episode {episode.family} seed {episode.seed} "
                         "has none (a version-1 dataset: generate it again)")
    blocks = {name: episode.blocks_xy[t, j] for j, name in enumerate(BLOCKS_8)
              if not np.isnan(episode.blocks_xy[t, j]).any()}          # NaN: not on this board
    return checked_sort_reply(episode.meta["goal"], blocks, low, form)


def episode_step_sample(episode, t: int, rng: random.Random, config: ChatDataConfig) -> ChatSample:
    """The conversation for step t of a demonstration (an `EpisodeDataset` episode)."""
    low = episode.low_level_instructions[t]
    if episode.family in LONG_HORIZON_FAMILIES:
        k = config.replan_every
        previous = episode.low_level_instructions[t - k] if t >= k else None
        stage = "start" if previous is None else ("regular" if previous == low else "transition")
        stages = getattr(episode, "stages", None)
        if (stages is not None and stages[t] == "stop") or \
                (t == len(episode.low_level_instructions) - 1 and getattr(episode, "success", False)):
            stage = "stop"   # the task is (about to be) complete
        if episode.family == "sort" and not config.sort_previous_step and stage != "stop":
            stage, previous = "start", None     # asked as the first re-plan, as request_message asks it
        checked = None
        if config.sort_checks and stage != "stop":
            checked = _checked_sort_answer(episode, t, low, config.sort_check_form)
        return long_horizon_sample(episode.instruction, low, stage, previous, rng, config, checked)
    if episode.family in REASONING_FAMILIES:
        return reasoning_sample(episode, t, rng, config)
    return actionable_sample(low, low, rng, config)


def reasoning_sample(episode, t: int, rng: random.Random, config: ChatDataConfig) -> ChatSample:
    """Step t of a reasoning demonstration. While the task's block is still the one closest to the
    corner (always at t = 0; later with probability 1/2), the request is the abstract goal alone
    and the detailed answer states the first hop before the step. Otherwise the request carries
    the previous step, as at a re-plan after the block has moved, and the answer keeps going with
    it. Demonstrations without the task's goal or block positions get the plain form."""
    low = episode.low_level_instructions[t]
    goal = (getattr(episode, "meta", None) or {}).get("goal") or {}
    blocks = getattr(episode, "blocks_xy", None)
    if "corner" not in goal or "block" not in goal or blocks is None:
        return actionable_sample(episode.instruction, low, rng, config, form="reasoning")
    from sim_bridge.constants import BLOCKS_8, REASONING_CLOSEST_MARGIN

    on_board = {n: (float(x), float(y)) for n, (x, y) in zip(BLOCKS_8, blocks[t]) if x == x}   # NaN = absent
    fresh = t == 0 or (closest_block(on_board, goal["corner"], REASONING_CLOSEST_MARGIN) == goal["block"]
                       and rng.random() < 0.5)
    mode = "short" if rng.random() < config.short_prob else "full"
    user = replan_user_message(episode.instruction, None if fresh else episode.low_level_instructions[t - 1], mode)
    if mode == "short":
        answer = short_answer(rng)
    elif fresh and config.reasoning_hops == 2 and {"attribute", "target_block"} <= set(goal):
        answer = REASONING_TWO_HOP_ANSWER.format(hop1=first_hop(goal["block"], goal["corner"], config.first_hop_form),
                                                 hop2=second_hop(goal["block"], goal["attribute"], goal["target_block"],
                                                                 config.partner_form),
                                                 i=_check_text("low_level", low))
    elif fresh:
        answer = REASONING_ANSWER.format(hop1=first_hop(goal["block"], goal["corner"], config.first_hop_form),
                                         i=_check_text("low_level", low))
    else:
        answer = LONG_HORIZON_ANSWERS["regular"].format(i=_check_text("low_level", low))
    return ChatSample([{"role": "user", "content": user}, {"role": "assistant", "content": answer}],
                      mode, "reasoning" if fresh else "reasoning:continue", low.strip().rstrip("."))


def first_hop(block: str, corner: str, form: str) -> str:
    """"The red moon is closest to the top left corner" (or the corner-first form), capitalised."""
    text = FIRST_HOP_FORMS[form].format(block=block, corner=corner)
    return text[0].upper() + text[1:]


def partner_phrase(block: str, attribute: str, partner: str, form: str) -> str:
    """How a scene-text clause names `block`'s partner (PARTNER_FORMS): "same shape: blue moon",
    or with "value" "the other moon is the blue moon" / "the other red block is the red pentagon"
    ("keyed" clauses are the label ones)."""
    if form in ("label", "keyed"):
        return f"same {attribute}: {partner}"
    value = block.split()[ATTRIBUTE_PART[attribute]]
    return f"the other {value} is the {partner}" if attribute == "shape" else \
        f"the other {value} block is the {partner}"


def second_hop(block: str, attribute: str, partner: str, form: str) -> str:
    """The second hop of a two-hop answer: "The other block of the same shape is the blue moon"
    ("label"), or ("value") the request's attribute, then the clause's own phrase: "Of the same
    shape, the other moon is the blue moon". Each word then depends on the few before it: the
    attribute is copied from the request's last words, the shared word follows from it and the
    first hop's block, and the partner from the clause that has the same phrase. Or ("keyed") both
    keys of the lookup just before the partner: "The block of the same shape as the red moon is the
    blue moon"."""
    if form == "label":
        return f"The other block of the same {attribute} is the {partner}"
    if form == "keyed":
        return f"The block of the same {attribute} as the {block} is the {partner}"
    return f"Of the same {attribute}, {partner_phrase(block, attribute, partner, form)}"


def partner_of(block: str, attribute: str, names) -> str | None:
    """The one other block among `names` of the same colour or shape as `block`, or None."""
    part = ATTRIBUTE_PART[attribute]
    partners = [n for n in names if n != block and n.split()[part] == block.split()[part]]
    return partners[0] if len(partners) == 1 else None


def block_named_closest(text: str, corner: str, form: str) -> str | None:
    """The block that `text` (a scene text or an answer, in FIRST_HOP_FORMS[form], any case) says
    is closest to `corner`, or None."""
    pattern = re.escape(FIRST_HOP_FORMS[form]).replace(re.escape("{block}"), "([a-z]+ [a-z]+)")
    m = re.search(pattern.replace(re.escape("{corner}"), re.escape(corner)), text, re.IGNORECASE)
    return m.group(1).lower() if m else None


def closest_block(blocks: dict, corner: str, margin: float) -> str | None:
    """The block of {name: (x, y) metres} closest to `corner`, or None when the two closest are
    within `margin` of each other (or there are fewer than two)."""
    from sim_bridge.constants import CORNERS

    cx, cy = CORNERS[corner]
    dist = {n: ((x - cx) ** 2 + (y - cy) ** 2) ** 0.5 for n, (x, y) in blocks.items()}
    ranked = sorted(dist, key=dist.get)
    if len(ranked) < 2 or dist[ranked[1]] - dist[ranked[0]] < margin:
        return None
    return ranked[0]


def scene_question_sample(blocks: dict, rng: random.Random, margin: float = 0.03,
                          form: str = "block_first") -> ChatSample | None:
    """"Which block is closest to the {corner}?" answered from `blocks` {name: (x, y) metres} of the
    frame; None when the two closest are within `margin` of each other (the reasoning task rejects
    such boards too). `form`: how the answer says it (FIRST_HOP_FORMS). A chat answer: no <ACT>,
    no latent."""
    from sim_bridge.constants import CORNERS

    if len(blocks) < 2:
        return None
    corner = rng.choice(sorted(CORNERS))
    closest = closest_block(blocks, corner, margin)
    if closest is None:
        return None
    mode = rng.choice(("short", "full"))
    return ChatSample([{"role": "user", "content": f"Which block is closest to the {corner}?"},
                       {"role": "assistant", "content": first_hop(closest, corner, form) + "."}],
                      mode, "scene_question")


def partner_question_sample(blocks, rng: random.Random) -> ChatSample | None:
    """"Which block has the same {color|shape} as the {block}?" over the block names `blocks` on the
    board, answered with the one other block that shares it; None when no block has exactly one
    such partner. A chat answer: no <ACT>, no latent."""
    names = sorted(blocks)
    options = [(name, attribute, partner_of(name, attribute, names))
               for name in names for attribute in sorted(ATTRIBUTE_PART)]
    options = [o for o in options if o[2] is not None]
    if not options:
        return None
    block, attribute, partner = rng.choice(options)
    mode = rng.choice(("short", "full"))
    return ChatSample([{"role": "user", "content": f"Which block has the same {attribute} as the {block}?"},
                       {"role": "assistant", "content": f"The {partner} has the same {attribute} as the {block}."}],
                      mode, "partner_question")


def replay_sample(prompt: str, answer: str, mode: str) -> ChatSample:
    if ACT_TOKEN in answer:
        raise ValueError(f"a replay answer must not contain {ACT_TOKEN}: {answer!r}")
    _check_text("answer", answer)
    return ChatSample([{"role": "user", "content": _check_text("prompt", prompt) and prompt.strip()},
                       {"role": "assistant", "content": answer.strip()}], mode, "replay")


def load_lines(name: str) -> list[str]:
    """A text file from lcb_ros/data: one item per line, '#' comments and blank lines skipped."""
    text = resources.files("lcb_ros.data").joinpath(name).read_text()
    return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]


def heldout_templates() -> list[str]:
    return [t.replace("{instruction}", "{i}") for t in load_lines("heldout_question_templates.txt")]
