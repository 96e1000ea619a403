"""The pybullet world of the Panda tabletop: build, place a start state, step physics, snapshot, render."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from sim_bridge.panda import constants as C
from sim_bridge.panda.assets import DESK_URDF
from sim_bridge.panda.robot import Panda
from sim_bridge.panda.state import BlockState, SceneState

DESK_LINKS = ("drawer", "slide_door", "button", "switch")  # desk link index i = joint i


@dataclass
class StartState:
    """A scene layout to start from (what the chain sampler draws)."""

    blocks: dict  # name -> (x, y, yaw) on the table
    drawer: float = 0.0  # drawer joint (0 closed, DRAWER_TRAVEL open)
    slider: float = 0.0  # sliding door joint (0 right, SLIDER_TRAVEL left)
    led: bool = False
    light: bool = False  # sets the switch to the matching end of its travel


def sample_block_layout(rng: np.random.Generator) -> dict:
    """Non-overlapping (x, y, yaw) for every block inside the block region."""
    for _ in range(1000):
        layout = {}
        for name in C.BLOCK_NAMES:
            xy = rng.uniform([C.BLOCK_REGION_X[0], C.BLOCK_REGION_Y[0]], [C.BLOCK_REGION_X[1], C.BLOCK_REGION_Y[1]])
            layout[name] = (float(xy[0]), float(xy[1]), float(rng.uniform(-np.pi / 2, np.pi / 2)))
        pts = np.array([v[:2] for v in layout.values()])
        dists = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts))
        if dists.min() >= C.MIN_BLOCK_SEPARATION:
            return layout
    raise RuntimeError("could not place the blocks without overlap in 1000 tries")


class PandaScene:
    """Owns one pybullet DIRECT client with the desk, the robot and three blocks."""

    def __init__(self, full_meshes: bool = False):
        self.full_meshes = full_meshes  # pybullet_data's ~100 k-triangle visuals (speed baseline only)
        self.client = p.connect(p.DIRECT)
        self.static_view = p.computeViewMatrix(C.STATIC_EYE, C.STATIC_TARGET, C.STATIC_UP)
        self.static_proj = p.computeProjectionMatrixFOV(C.STATIC_FOV_DEG, 1.0, C.CAMERA_NEAR, C.CAMERA_FAR)
        self.gripper_proj = p.computeProjectionMatrixFOV(C.GRIPPER_FOV_DEG, 1.0, C.CAMERA_NEAR, C.CAMERA_FAR)

    def close(self):
        if getattr(self, "robot", None) is not None:
            self.robot.close()
            self.robot = None
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    # --- building -------------------------------------------------------------------------
    def build(self, start: StartState):
        """Rebuild the world from scratch (same start -> same physics, whatever ran before)."""
        cid = self.client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(1.0 / C.PHYSICS_HZ, physicsClientId=cid)
        self.desk = p.loadURDF(str(DESK_URDF), useFixedBase=True, physicsClientId=cid)
        if getattr(self, "robot", None) is not None:
            self.robot.close()  # its IK twin lives in a client of its own
        self.robot = Panda(cid, self.full_meshes)
        self.blocks = {}
        for name, (size, rgba) in C.BLOCKS.items():
            half = [s / 2 for s in size]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=cid)
            x, y, yaw = start.blocks[name]
            body = p.createMultiBody(C.BLOCK_MASS, col, vis, [x, y, half[2] + 0.001],
                                     p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=cid)
            p.changeDynamics(body, -1, lateralFriction=C.BLOCK_FRICTION, physicsClientId=cid)
            self.blocks[name] = body
        self.body_names = {body: name for name, body in self.blocks.items()}
        for joint, value in enumerate((start.drawer, start.slider, 0.0,
                                       C.SWITCH_TRAVEL if start.light else 0.0)):
            p.resetJointState(self.desk, joint, value, physicsClientId=cid)
        self._hold_fixtures()
        self.led = bool(start.led)
        self.light = bool(start.light)
        self._button_armed = True
        self._paint_lamps(force=True)
        for _ in range(C.SETTLE_STEPS):
            p.stepSimulation(physicsClientId=cid)
        self._base_shapes = self._shapes(self.desk, only_link=-1)
        self._background = {}  # static-camera size -> (rgb, depth) of the desk's fixed base alone

    def _hold_fixtures(self):
        # Velocity motors with a small force act as friction: parts stay where the robot leaves them.
        for joint in (0, 1, 3):
            p.setJointMotorControl2(self.desk, joint, p.VELOCITY_CONTROL, targetVelocity=0,
                                    force=C.JOINT_FRICTION, physicsClientId=self.client)
        # The button is a spring: a weak position motor pushes it back up.
        p.setJointMotorControl2(self.desk, 2, p.POSITION_CONTROL, targetPosition=0.0,
                                force=C.BUTTON_SPRING_FORCE, physicsClientId=self.client)

    # --- stepping -------------------------------------------------------------------------
    def step_physics(self, n: int = C.PHYSICS_STEPS_PER_CONTROL):
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
            self._update_button()
        self.light = self.joint(3) > C.SWITCH_ON_ABOVE
        self._paint_lamps()

    def _update_button(self):
        depth = self.joint(2)
        if self._button_armed and depth > C.BUTTON_PRESS_DEPTH:
            self.led = not self.led
            self._button_armed = False
        elif depth < C.BUTTON_RELEASE_DEPTH:
            self._button_armed = True

    def _paint_lamps(self, force: bool = False):
        shown = (self.led, self.light)
        if force or shown != getattr(self, "_painted", None):
            p.changeVisualShape(self.desk, 4, rgbaColor=C.LED_RGBA[self.led], physicsClientId=self.client)
            p.changeVisualShape(self.desk, 5, rgbaColor=C.BULB_RGBA[self.light], physicsClientId=self.client)
            self._painted = shown

    # --- reading --------------------------------------------------------------------------
    def joint(self, index: int) -> float:
        return float(p.getJointState(self.desk, index, physicsClientId=self.client)[0])

    def _contact_name(self, body: int, link: int, z: float) -> str:
        if body == self.robot.body:
            return "gripper" if link in C.FINGER_LINKS else "robot"
        if body == self.desk:
            if link == -1:
                return "table" if z < 0.005 else "fixture"
            return DESK_LINKS[link] if link < len(DESK_LINKS) else "fixture"
        return self.body_names.get(body, "fixture")

    def block_state(self, name: str) -> BlockState:
        body = self.blocks[name]
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        contacts = frozenset(self._contact_name(c[2], c[4], c[5][2])
                             for c in p.getContactPoints(bodyA=body, physicsClientId=self.client))
        return BlockState(np.asarray(pos), np.asarray(p.getEulerFromQuaternion(orn)), contacts)

    def snapshot(self, step: int = 0) -> SceneState:
        tcp_pos, tcp_euler = self.robot.tcp_pose()
        return SceneState(
            blocks={name: self.block_state(name) for name in self.blocks},
            drawer=self.joint(0), slider=self.joint(1), button=self.joint(2), switch=self.joint(3),
            led=self.led, light=self.light, tcp_pos=tcp_pos, tcp_euler=tcp_euler,
            gripper_width=self.robot.gripper_width(), step=step)

    # --- cameras --------------------------------------------------------------------------
    def _shapes(self, body: int, only_link: int | None = None) -> list:
        """[(link, shape index within the link, rgba)] of a body's visual shapes."""
        out, counts = [], {}
        for v in p.getVisualShapeData(body, physicsClientId=self.client):
            link = v[1]
            k = counts.get(link, 0)
            counts[link] = k + 1
            if only_link is None or link == only_link:
                out.append((body, link, k, v[7]))
        return out

    def _show(self, shapes, visible: bool):
        # TinyRenderer skips fully transparent shapes, so hiding costs nothing at render time.
        for body, link, k, rgba in shapes:
            p.changeVisualShape(body, link, shapeIndex=k, rgbaColor=rgba if visible else (1, 1, 1, 0),
                                physicsClientId=self.client)

    def _render(self, size, view, proj, depth: bool = False):
        img = p.getCameraImage(size, size, view, proj, renderer=p.ER_TINY_RENDERER,
                               flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.client)
        rgb = np.asarray(img[2], dtype=np.uint8).reshape(size, size, 4)[:, :, :3].copy()  # (S, S, 3)
        return (rgb, np.asarray(img[3], dtype=np.float32).reshape(size, size)) if depth else rgb

    def render_static(self, size: int = C.STATIC_SIZE) -> np.ndarray:
        """The static camera. The desk's fixed base (most of the pixels) is rendered once per world
        and composited by depth under a per-frame render of everything that can move: same image,
        about half the cost."""
        if size not in self._background:
            moving = self._shapes(self.robot.body) + [s for b in self.blocks.values() for s in self._shapes(b)]
            moving += [s for s in self._shapes(self.desk) if s[1] != -1]
            self._show(moving, False)
            self._background[size] = self._render(size, self.static_view, self.static_proj, depth=True)
            self._show(moving, True)
        bg_rgb, bg_depth = self._background[size]
        self._show(self._base_shapes, False)
        rgb, depth = self._render(size, self.static_view, self.static_proj, depth=True)
        self._show(self._base_shapes, True)
        nearer = depth < bg_depth  # (S, S): a moving part in front of the fixed desk
        return np.where(nearer[:, :, None], rgb, bg_rgb)

    def render_static_direct(self, size: int = C.STATIC_SIZE) -> np.ndarray:
        """The static camera rendered in one pass (the reference the composite must match)."""
        return self._render(size, self.static_view, self.static_proj)

    def render_gripper(self, size: int = C.GRIPPER_SIZE) -> np.ndarray:
        pos, rot = self.robot.camera_pose()
        forward, up = rot[:, 2], rot[:, 0]  # hand z points out between the fingers
        eye = pos + 0.05 * up  # beside the hand, like CALVIN's wrist camera
        view = p.computeViewMatrix(eye, eye + forward, up)
        return self._render(size, view, self.gripper_proj)
