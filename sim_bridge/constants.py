"""Every number of the tabletop pushing benchmark (Language-Table convention).

Source: the published Language-Table benchmark numbers. Distances in metres on block base positions in the
table plane. Directions: up = -x, down = +x, left = -y, right = +y.
"""
from __future__ import annotations

import math

# --- board and sampling box -------------------------------------------------------------
X_MIN, X_MAX = 0.15, 0.60
Y_MIN, Y_MAX = -0.3048, 0.3048
BOARD_CENTER = (0.375, 0.0)
SAMPLING_MARGIN = 0.08  # sampling box = board shrunk by this on each side
SAMPLE_X_MIN, SAMPLE_X_MAX = X_MIN + SAMPLING_MARGIN, X_MAX - SAMPLING_MARGIN
SAMPLE_Y_MIN, SAMPLE_Y_MAX = Y_MIN + SAMPLING_MARGIN, Y_MAX - SAMPLING_MARGIN

# --- blocks -----------------------------------------------------------------------------
COLORS = {
    "red": (1.0, 0.4, 0.4),
    "blue": (0.4, 0.4, 1.0),
    "green": (0.4, 1.0, 0.4),
    "yellow": (1.0, 1.0, 0.4),
}
SHAPES = ("moon", "cube", "star", "pentagon")
BLOCK_HEIGHT = 0.0381
# (length along block x, length along block y) of each footprint
BLOCK_FOOTPRINTS = {
    "cube": (0.040, 0.040),
    "moon": (0.053, 0.026),
    "star": (0.044, 0.041),
    "pentagon": (0.044, 0.041),
}
BLOCK_MASS = 0.01
BLOCK_LATERAL_FRICTION = 0.5
BLOCKS_4 = ("red moon", "blue cube", "green star", "yellow pentagon")
BLOCKS_8 = (
    "red moon", "red pentagon", "blue moon", "blue cube",
    "green cube", "green star", "yellow star", "yellow pentagon",
)
BLOCK_SETS = {4: BLOCKS_4, 8: BLOCKS_8}
# Reset rejection: a block may not overlap an earlier one (footprints, convex hulls at their yaws,
# closer than BLOCK_PLACEMENT_GAP) nor lie within MIN_EFFECTOR_CLEARANCE of the effector.
BLOCK_PLACEMENT_GAP = 0.002
MIN_EFFECTOR_CLEARANCE = 0.06
SETTLE_STEPS = 48  # physics steps after placement so blocks come to rest

# --- effector ---------------------------------------------------------------------------
EFFECTOR_RADIUS = 0.0127
EFFECTOR_LENGTH = 0.10
EFFECTOR_BOTTOM_Z = 0.008

# --- control ----------------------------------------------------------------------------
CONTROL_HZ = 10
PHYSICS_HZ = 240
PHYSICS_STEPS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # 24
MAX_DELTA = 0.1  # per-step action bound on each of Δx, Δy
MAX_EPISODE_STEPS = 200

# --- camera -----------------------------------------------------------------------------
CAMERA_EYE = (0.75, 0.0, 0.5)
CAMERA_TARGET = (0.387, 0.0, 0.0)
CAMERA_UP = (-1.0, 0.0, 0.0)  # image-up = -x; with this eye and target, image-right = +y
CAMERA_FOV_DEG = 38.6
IMAGE_WIDTH, IMAGE_HEIGHT = 320, 180
CAMERA_NEAR, CAMERA_FAR = 0.01, 10.0

# --- task families ----------------------------------------------------------------------
FAMILIES = (
    "block_to_block",
    "block_to_absolute_location",
    "block_to_relative_location",
    "block_next_to_block",
    "separate",
    "point_to_block",
    "reasoning",
    "sort",
)
BASIC_FAMILIES = FAMILIES[:6]
# The five families of the LCB paper's Table I ("block to block relative location" = next to).
LT5 = (
    "block_to_block",
    "block_next_to_block",
    "separate",
    "block_to_relative_location",
    "block_to_absolute_location",
)

# block to block
BLOCK_TO_BLOCK_MIN_START = 0.06
BLOCK_TO_BLOCK_SUCCESS = 0.05

# block to absolute location: name -> (x, y)
ABSOLUTE_LOCATIONS = {
    "top": (0.125, 0.0),
    "top left": (0.125, -0.3048),
    "top right": (0.125, 0.3048),
    "center": (0.35, 0.0),
    "center left": (0.35, -0.3048),
    "center right": (0.35, 0.3048),
    "bottom": (0.575, 0.0),
    "bottom left": (0.575, -0.3048),
    "bottom right": (0.575, 0.3048),
}
ABSOLUTE_SUCCESS = 0.115
ABSOLUTE_CENTER_SUCCESS = 0.10

# Directions as unit vectors in the table plane (up = -x, left = -y); diagonals normalised.
_D = 1.0 / math.sqrt(2.0)
DIRECTIONS = {
    "up": (-1.0, 0.0),
    "down": (1.0, 0.0),
    "left": (0.0, -1.0),
    "right": (0.0, 1.0),
    "up left": (-_D, -_D),
    "up right": (-_D, _D),
    "down left": (_D, -_D),
    "down right": (_D, _D),
}

# block to relative location
RELATIVE_MAGNITUDES = {"slight": 0.15, "full": 0.25}
RELATIVE_SUCCESS = 0.10

# block next to block: offsets from B (axis 0.08; diagonal (±0.04, ±0.04))
NEXT_TO_AXIS_OFFSET = 0.08
NEXT_TO_DIAGONAL_OFFSET = 0.04
NEXT_TO_SUCCESS = 0.04
NEXT_TO_SCALES = tuple(0.5 + i * (1.1 - 0.5) / 9 for i in range(10))  # 10 steps 0.5..1.1
NEXT_TO_MAX_TARGET_MOTION = 0.05

# separate
SEPARATE_NEIGHBOUR_DIST = 0.08
SEPARATE_PUSH_DIST = 0.1
SEPARATE_SUCCESS = 0.025

# point to block
POINT_MIN_START = 0.06
POINT_SUCCESS = 0.05

# --- higher-level tasks -----------------------------------------------------------------
# Board corners by name (reasoning: "the block closest to the {corner}").
CORNERS = {
    "top left corner": (X_MIN, Y_MIN),
    "top right corner": (X_MIN, Y_MAX),
    "bottom left corner": (X_MAX, Y_MIN),
    "bottom right corner": (X_MAX, Y_MAX),
}
# Reasoning boards are rejected when the closest and second-closest blocks to the corner are
# nearer in distance than this: the question must have one answer a viewer can see.
REASONING_CLOSEST_MARGIN = 0.03
# Sort: a block is "in" its corner when within SORT_SUCCESS of the corner region centre, which
# is the board corner moved SORT_CORNER_INSET towards the board centre on each axis (a block
# cannot be pushed past the board corner: the effector stays on the board).
SORT_CORNER_INSET = 0.06
SORT_SUCCESS = 0.10
# Sort's corner for each colour when the request names none and the task is made with
# unnamed="fixed" (planner training data; the benchmark's sort uses the cheapest assignment).
SORT_UNNAMED = ("cheapest", "fixed")  # how sort assigns corners when the request names none
SORT_FIXED_ASSIGNMENT = {"red": "top left corner", "blue": "top right corner",
                         "green": "bottom left corner", "yellow": "bottom right corner"}
SORT_STEPS_PER_BLOCK = 120  # step budget = this x number of blocks assigned to corners
