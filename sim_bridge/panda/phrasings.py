"""Instructions for every Panda task: a training set and a separate evaluation-only paraphrase set.

The evaluation set shares no sentence with the training set (a test checks it), so an evaluation
with `split="eval"` measures generalisation to new wording, as CALVIN's enriched instructions do.
"""
from __future__ import annotations

from sim_bridge.panda.constants import BLOCK_NAMES

SPLITS = ("train", "eval")

_BLOCK_TEMPLATES = {
    "push_{c}_block_{d}": (
        ["push the {c} block to the {d}", "slide the {c} block {d}", "push the {c} block towards the {d}",
         "move the {c} block to the {d} by pushing it"],
        ["nudge the {c} block over to the {d}", "shove the {c} block {d}wards", "go push the {c} block a bit to the {d}"],
    ),
    "lift_{c}_block": (
        ["lift the {c} block", "pick up the {c} block", "grasp the {c} block and lift it", "raise the {c} block up"],
        ["take the {c} block off the table", "hold the {c} block up in the air", "grab the {c} block and pick it up"],
    ),
    "rotate_{c}_block_{d}": (
        ["rotate the {c} block to the {d}", "turn the {c} block {d}", "rotate the {c} block towards the {d}",
         "twist the {c} block to the {d}"],
        ["spin the {c} block {d}wards", "give the {c} block a turn to the {d}", "swivel the {c} block to the {d}"],
    ),
    "place_{c}_block_in_drawer": (
        ["put the {c} block in the drawer", "place the {c} block into the drawer", "store the {c} block in the drawer",
         "move the {c} block into the drawer"],
        ["drop the {c} block inside the drawer", "tuck the {c} block away in the drawer", "the {c} block goes in the drawer"],
    ),
    "stack_{c}_block_on_{o}_block": (
        ["stack the {c} block on the {o} block", "put the {c} block on top of the {o} block",
         "place the {c} block onto the {o} block", "stack the {c} block on top of the {o} one"],
        ["build a tower with the {c} block above the {o} block", "set the {c} block down on the {o} block",
         "pile the {c} block onto the {o} block"],
    ),
}

_FIXTURE_PHRASES = {
    "open_drawer": (["open the drawer", "pull the drawer open", "slide the drawer out", "open the drawer please"],
                    ["pull out the drawer", "get the drawer open", "draw the drawer towards you"]),
    "close_drawer": (["close the drawer", "push the drawer shut", "slide the drawer in", "close the drawer please"],
                     ["shut the drawer", "push in the drawer", "get the drawer closed"]),
    "move_slider_left": (["move the sliding door to the left", "slide the door left", "push the slider to the left",
                          "move the slider left"],
                         ["shift the sliding door leftwards", "open the sliding door to the left side",
                          "slide the cabinet door over to the left"]),
    "move_slider_right": (["move the sliding door to the right", "slide the door right", "push the slider to the right",
                           "move the slider right"],
                          ["shift the sliding door rightwards", "open the sliding door to the right side",
                           "slide the cabinet door over to the right"]),
    "turn_on_led": (["turn on the led", "press the button to turn on the led", "switch the led on", "light up the led"],
                    ["make the green light come on", "push the button so the led lights up", "activate the led"]),
    "turn_off_led": (["turn off the led", "press the button to turn off the led", "switch the led off",
                      "make the led go dark"],
                     ["push the button so the led goes out", "deactivate the led", "get the led to stop glowing"]),
    "turn_on_lightbulb": (["turn on the light bulb", "move the switch to turn on the light", "switch the lamp on",
                           "turn on the yellow light"],
                          ["make the bulb light up", "slide the switch so the lamp shines", "get the light bulb glowing"]),
    "turn_off_lightbulb": (["turn off the light bulb", "move the switch to turn off the light", "switch the lamp off",
                            "turn off the yellow light"],
                           ["make the bulb go dark", "slide the switch so the lamp goes out", "kill the light bulb"]),
}


def _expand() -> dict:
    table = {name: (list(train), list(ev)) for name, (train, ev) in _FIXTURE_PHRASES.items()}
    for pattern, (train, ev) in _BLOCK_TEMPLATES.items():
        for c in BLOCK_NAMES:
            others = [o for o in BLOCK_NAMES if o != c] if "{o}" in pattern else [None]
            dirs = ("left", "right") if "{d}" in pattern else (None,)
            for o in others:
                for d in dirs:
                    name = pattern.format(c=c, o=o, d=d)
                    fill = lambda s: s.format(c=c, o=o, d=d)  # noqa: E731
                    table[name] = ([fill(s) for s in train], [fill(s) for s in ev])
    return table


PHRASES = _expand()  # task name -> (training phrasings, evaluation-only phrasings)


def phrasings(task: str, split: str = "train") -> list[str]:
    """All phrasings of `task` in `split` ("train" or "eval")."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if task not in PHRASES:
        raise ValueError(f"no phrasings for task {task!r}")
    return PHRASES[task][SPLITS.index(split)]


def canonical(task: str) -> str:
    """The first training phrasing: the instruction used when no sampling is wanted."""
    return phrasings(task, "train")[0]
