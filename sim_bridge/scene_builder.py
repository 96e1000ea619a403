"""The pybullet world of the pushing simulator: table, board, blocks, effector, camera.

One DIRECT client per builder. `build` removes every movable body and creates it again (over
shapes made once), so a scene depends only on the positions passed in (determinism across resets
is checked in tests/test_sim_env.py and tests/test_sim_episodes.py).

Rendering: the table and board never move and never occlude anything, so they are rendered once
into a background image; each frame renders only blocks and effector and composites them over
that background by depth. TinyRenderer's cost is mostly pixel fill, and the board covers most of
the frame: this cuts a 320x180 frame from ~17 ms to ~3 ms with the same pixels.
"""
from __future__ import annotations

import numpy as np
import pybullet as p

from sim_bridge import constants as C
from sim_bridge.block_shapes import hull_vertices, prism_mesh

LIGHT_DIRECTION = [0.3, 0.0, 1.0]
TABLE_RGBA = (0.30, 0.30, 0.32, 1.0)
BOARD_RGBA = (0.82, 0.80, 0.76, 1.0)
EFFECTOR_RGBA = (0.95, 0.95, 0.95, 1.0)
# The effector follows its target through a fixed constraint of bounded force: stiff enough to
# track 0.1 m per control step, soft enough that blocks are pushed, not teleported.
EFFECTOR_MAX_FORCE = 20.0
EFFECTOR_MASS = 0.1
TABLE_HALF_X, TABLE_HALF_Y = 0.45, 0.6


class SceneBuilder:
    def __init__(self, image_width: int, image_height: int):
        self.client = p.connect(p.DIRECT)
        self.width, self.height = image_width, image_height
        self.view = p.computeViewMatrix(C.CAMERA_EYE, C.CAMERA_TARGET, C.CAMERA_UP)
        self.projection = p.computeProjectionMatrixFOV(
            C.CAMERA_FOV_DEG, image_width / image_height, C.CAMERA_NEAR, C.CAMERA_FAR)
        self.background = self._render_background()
        self.blocks: dict[str, int] = {}
        self.effector = -1
        self.constraint = -1
        self._pivot_xy = np.zeros(2)  # where the constraint currently pulls the effector
        self._init_world()

    def _init_world(self) -> None:
        """Table and every shape, once. pybullet does not free mesh shapes on resetSimulation
        (~140 KB per reset), so resets remove and re-create bodies over these cached shapes."""
        cid = self.client
        p.resetSimulation(physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setTimeStep(1.0 / C.PHYSICS_HZ, physicsClientId=cid)
        self._make_table()
        self._visual: dict[str, int] = {}
        self._collision: dict[str, int] = {}
        for shape in C.SHAPES:
            self._collision[shape] = p.createCollisionShape(p.GEOM_MESH, vertices=hull_vertices(shape),
                                                            physicsClientId=cid)
            mesh = prism_mesh(shape)
            for color, rgb in C.COLORS.items():
                self._visual[f"{color} {shape}"] = p.createVisualShape(
                    p.GEOM_MESH, vertices=mesh["vertices"], indices=mesh["indices"],
                    normals=mesh["normals"], rgbaColor=(*rgb, 1.0), physicsClientId=cid)
        self._effector_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=C.EFFECTOR_RADIUS,
                                                    height=C.EFFECTOR_LENGTH, physicsClientId=cid)
        self._effector_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=C.EFFECTOR_RADIUS,
                                                 length=C.EFFECTOR_LENGTH, rgbaColor=EFFECTOR_RGBA,
                                                 physicsClientId=cid)

    def build(self, names, xys, yaws, effector_xy) -> None:
        cid = self.client
        if self.constraint >= 0:
            p.removeConstraint(self.constraint, physicsClientId=cid)
        for body in [*self.blocks.values(), self.effector]:
            if body >= 0:
                p.removeBody(body, physicsClientId=cid)
        self.blocks = {}
        for name, xy, yaw in zip(names, xys, yaws):
            self.blocks[name] = self._make_block(name, xy, yaw)
        self._make_effector(effector_xy)
        self._pivot_xy = np.asarray(effector_xy, dtype=np.float64).copy()

    def _render_background(self) -> np.ndarray:
        p.resetSimulation(physicsClientId=self.client)
        self._make_table(visual=True)
        rgb, _ = self._render_raw()
        p.resetSimulation(physicsClientId=self.client)
        return rgb

    def _make_table(self, visual: bool = False) -> None:
        cid = self.client
        half = [TABLE_HALF_X, TABLE_HALF_Y, 0.01]
        if not visual:  # physics only; its pixels come from the background image
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            # a fully transparent visual: without one, the renderer would draw the collision box
            hidden = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=(0, 0, 0, 0),
                                         physicsClientId=cid)
            table = p.createMultiBody(0, col, hidden, basePosition=[0.4, 0, -0.01], physicsClientId=cid)
            p.changeDynamics(table, -1, lateralFriction=C.BLOCK_LATERAL_FRICTION, physicsClientId=cid)
            return
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=TABLE_RGBA, physicsClientId=cid)
        p.createMultiBody(0, -1, vis, basePosition=[0.4, 0, -0.01], physicsClientId=cid)
        board_half = [(C.X_MAX - C.X_MIN) / 2, (C.Y_MAX - C.Y_MIN) / 2, 0.0005]
        board_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=board_half, rgbaColor=BOARD_RGBA,
                                        physicsClientId=cid)
        p.createMultiBody(0, -1, board_vis, basePosition=[*C.BOARD_CENTER, 0.0], physicsClientId=cid)

    def _make_block(self, name: str, xy, yaw: float) -> int:
        cid = self.client
        orn = p.getQuaternionFromEuler([0, 0, float(yaw)])
        body = p.createMultiBody(C.BLOCK_MASS, self._collision[name.split()[1]], self._visual[name],
                                 basePosition=[xy[0], xy[1], C.BLOCK_HEIGHT / 2 + 1e-4],
                                 baseOrientation=orn, physicsClientId=cid)
        p.changeDynamics(body, -1, lateralFriction=C.BLOCK_LATERAL_FRICTION, physicsClientId=cid)
        return body

    def _make_effector(self, xy) -> None:
        cid = self.client
        pos = self._effector_pos(xy)
        self.effector = p.createMultiBody(EFFECTOR_MASS, self._effector_col, self._effector_vis,
                                          basePosition=pos, physicsClientId=cid)
        p.changeDynamics(self.effector, -1, lateralFriction=0.1, linearDamping=0, angularDamping=0,
                         physicsClientId=cid)
        self.constraint = p.createConstraint(self.effector, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                             pos, physicsClientId=cid)
        p.changeConstraint(self.constraint, pos, maxForce=EFFECTOR_MAX_FORCE, physicsClientId=cid)

    @staticmethod
    def _effector_pos(xy) -> list[float]:
        return [float(xy[0]), float(xy[1]), C.EFFECTOR_BOTTOM_Z + C.EFFECTOR_LENGTH / 2]

    def settle(self, effector_xy) -> None:
        self.drive(effector_xy, C.SETTLE_STEPS)

    def drive(self, target_xy, physics_steps: int) -> None:
        """Move the effector's constraint target to target_xy and advance physics."""
        cid = self.client
        start = self._pivot_xy
        end = np.asarray(target_xy, dtype=np.float64)
        # Interpolate the pivot over the control step (as a position-controlled arm would move)
        # so a 0.1 m step does not become a single impulse.
        for k in range(1, physics_steps + 1):
            xy = start + (end - start) * (k / physics_steps)
            p.changeConstraint(self.constraint, self._effector_pos(xy), maxForce=EFFECTOR_MAX_FORCE,
                               physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
        self._pivot_xy = end

    def block_xy(self, name: str) -> np.ndarray:
        pos, _ = p.getBasePositionAndOrientation(self.blocks[name], physicsClientId=self.client)
        return np.array(pos[:2])

    def block_yaw(self, name: str) -> float:
        _, orn = p.getBasePositionAndOrientation(self.blocks[name], physicsClientId=self.client)
        return float(p.getEulerFromQuaternion(orn)[2])

    def effector_xy(self) -> np.ndarray:
        pos, _ = p.getBasePositionAndOrientation(self.effector, physicsClientId=self.client)
        return np.array(pos[:2])

    def _render_raw(self) -> tuple[np.ndarray, np.ndarray]:
        _, _, rgba, depth, _ = p.getCameraImage(
            self.width, self.height, self.view, self.projection, renderer=p.ER_TINY_RENDERER,
            shadow=0, lightDirection=LIGHT_DIRECTION, flags=p.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        depth = np.asarray(depth, dtype=np.float32).reshape(self.height, self.width)
        return np.ascontiguousarray(rgba[:, :, :3]), depth

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 camera image: image-up = -x, image-right = +y."""
        rgb, depth = self._render_raw()
        foreground = depth < 1.0 - 1e-6  # (H, W) pixels where a block or the effector was drawn
        out = self.background.copy()
        out[foreground] = rgb[foreground]
        return out

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            finally:
                self.client = -1
