"""Every number of the 7-DoF Panda tabletop (CALVIN convention).

Source: the published CALVIN conventions (7-DoF Panda); the layout numbers are this stand-in's
own (CALVIN's desk is not installable here) and are documented in docs/panda.md.

World frame: the robot base is at the origin on the table top (z = 0), facing +x.
Directions in instructions are the robot's (and the static camera's, which looks over the robot's
shoulder): left = +y, right = -y, up = +z. Rotating left = counter-clockwise seen from above (+yaw).
"""
from __future__ import annotations

import math

# --- control (spec) -------------------------------------------------------------------------
CONTROL_HZ = 30
PHYSICS_HZ = 240
PHYSICS_STEPS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # 8
POSITION_SCALE = 0.02  # metres per unit of action[0:3]
EULER_SCALE = 0.05  # radians per unit of action[3:6]
ACTION_DIM = 7  # dx dy dz droll dpitch dyaw gripper
GRIPPER_OPEN, GRIPPER_CLOSE = 1.0, -1.0
MAX_SUBTASK_STEPS = 360  # spec: each subtask of a chain gets at most this many steps
CHAIN_LENGTH = 5

# --- robot ----------------------------------------------------------------------------------
NUM_ARM_JOINTS = 7
FINGER_JOINTS = (9, 10)
TCP_LINK = 11  # panda_grasptarget: between the finger tips
HAND_LINK = 8
FINGER_LINKS = (9, 10)
FINGER_MAX = 0.04  # per finger; gripper width = sum of both
FINGER_FORCE = 40.0  # N per finger when closing on a block
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
# Joint configuration at reset: TCP near HOME_TCP, gripper pointing down.
HOME_JOINTS = (0.0, -0.25, 0.0, -2.2, 0.0, 1.95, math.pi / 4)
HOME_TCP = (0.40, 0.0, 0.25)
DOWN_EULER = (math.pi, 0.0, 0.0)  # roll pitch yaw of a gripper pointing straight down
# The commanded target is clipped to this box (metres) so IK is always asked something reachable.
TARGET_LOW = (0.22, -0.52, 0.008)
TARGET_HIGH = (0.80, 0.52, 0.40)
IK_ITERATIONS = 20  # pybullet IK iterations per call
IK_OUTER_ITERATIONS = 8  # calls on the kinematic twin, each from the previous solution
IK_TOLERANCE = 1e-3  # metres: stop iterating once the twin's TCP is this close
IK_RESIDUAL = 1e-4
TIP_BELOW_TCP = 0.0113  # finger tips reach this far below the TCP (collision-mesh AABB)
CLOSED_FINGERS_HALF = (0.0145, 0.030)  # closed pair half extent: across, along the finger axis

# --- table ----------------------------------------------------------------------------------
TABLE_X = (0.12, 1.00)
TABLE_Y = (-0.62, 0.62)
TABLE_THICKNESS = 0.04

# --- blocks (CALVIN's red cube, long blue block, flat pink block) ---------------------------
BLOCKS = {  # name -> (full size x, y, z in metres, rgba)
    "red": ((0.050, 0.050, 0.050), (0.85, 0.15, 0.15, 1.0)),
    "blue": ((0.080, 0.045, 0.045), (0.15, 0.25, 0.85, 1.0)),
    "pink": ((0.060, 0.050, 0.035), (0.95, 0.45, 0.70, 1.0)),
}
BLOCK_NAMES = tuple(BLOCKS)
BLOCK_MASS = 0.08
BLOCK_FRICTION = 0.8
# Start positions are sampled here (block centres), away from every fixture and every push's end.
BLOCK_REGION_X = (0.38, 0.58)
BLOCK_REGION_Y = (-0.10, 0.10)
MIN_BLOCK_SEPARATION = 0.11  # open fingers around one block must clear the next
SETTLE_STEPS = 60  # physics steps after placement so blocks come to rest

# --- drawer: an open-top tray sliding toward the robot (-x) out of a cabinet -----------------
DRAWER_Y = -0.40  # tray centre y
DRAWER_CLOSED_X = 0.63  # tray centre x when closed
DRAWER_SIZE = (0.22, 0.20, 0.06)  # tray outer x, y, wall height
DRAWER_WALL = 0.01
DRAWER_TRAVEL = 0.20  # joint range [0, travel]; positive = open (tray moved toward the robot)
CABINET_X = (0.50, 0.78)  # the cabinet top covers the tray when closed
CABINET_TOP_Z = (0.08, 0.095)
HANDLE_OFFSET = 0.06  # handle bar centre in front of the tray front face: closed fingers fit the gap
HANDLE_SIZE = (0.015, 0.12, 0.02)
HANDLE_POST_Y = 0.05  # posts outside the closed fingers' width
HANDLE_Z = 0.045

# --- sliding door on a shelf at the back, moving along y ------------------------------------
SHELF_X = (0.79, 0.92)  # far enough back that a hand over any block clears the knob
SHELF_Y = (-0.24, 0.34)
SHELF_HEIGHT = 0.22
DOOR_X = 0.79  # door panel centre x
DOOR_WIDTH = 0.26
DOOR_Y0 = -0.08  # door centre y at joint 0 ("right"); travel moves it left (+y)
SLIDER_TRAVEL = 0.26
KNOB_SIZE = (0.08, 0.03, 0.05)  # protrudes from the door toward the robot (room for the hand)
KNOB_Z = 0.10

# --- button (toggles the LED) and switch (drives the light bulb) ----------------------------
BUTTON_XY = (0.32, 0.30)
BUTTON_HOUSING = (0.06, 0.06, 0.03)
BUTTON_CAP = (0.035, 0.035, 0.015)
BUTTON_TRAVEL = 0.012
BUTTON_PRESS_DEPTH = 0.008  # depressed past this -> the LED toggles (once per press)
BUTTON_RELEASE_DEPTH = 0.003  # must rise above this before the next press counts
LED_XY = (0.32, 0.37)
SWITCH_XY = (0.52, 0.36)  # switch base centre; the knob slides along +y from SWITCH_XY[1] - 0.03
SWITCH_TRAVEL = 0.06
SWITCH_ON_ABOVE = 0.03  # light is on while the switch joint is above this
SWITCH_KNOB = (0.02, 0.02, 0.04)
BULB_XYZ = (0.62, 0.46, 0.16)
LED_RGBA = {False: (0.25, 0.25, 0.25, 1.0), True: (0.1, 1.0, 0.2, 1.0)}
BULB_RGBA = {False: (0.45, 0.45, 0.40, 1.0), True: (1.0, 0.95, 0.3, 1.0)}
JOINT_FRICTION = 2.0  # N resisting the drawer/door/switch so they stay where they are left
BUTTON_SPRING_FORCE = 3.0

# --- cameras (spec: static 200x200, gripper 84x84) -------------------------------------------
STATIC_SIZE = 200
GRIPPER_SIZE = 84
STATIC_EYE = (-0.05, 0.50, 1.10)  # behind the robot's left shoulder: the arm hides little of the desk
STATIC_TARGET = (0.55, -0.05, 0.0)
STATIC_UP = (1.0, 0.0, 0.0)  # image-up is roughly +x (away from the robot), image-left roughly +y
STATIC_FOV_DEG = 45.0
GRIPPER_FOV_DEG = 75.0
CAMERA_NEAR, CAMERA_FAR = 0.01, 3.0

# --- proprioception (spec: 15 values) --------------------------------------------------------
PROPRIO_FIELDS = (
    "tcp_x", "tcp_y", "tcp_z", "tcp_roll", "tcp_pitch", "tcp_yaw", "gripper_width",
    "q1", "q2", "q3", "q4", "q5", "q6", "q7", "last_gripper_action",
)
PROPRIO_DIM = len(PROPRIO_FIELDS)  # 15
