"""The Franka Panda: loading, IK toward a target TCP pose, gripper, proprioception."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data

from sim_bridge.panda import constants as C
from sim_bridge.panda.assets import panda_urdf_path


class Panda:
    """A Panda on the origin; `drive(pos, euler, gripper)` sets joint motor targets for one step."""

    def __init__(self, client: int, full_meshes: bool = False):
        self.client = client
        urdf = str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf") if full_meshes else panda_urdf_path()
        self.body = p.loadURDF(urdf, [0, 0, 0], useFixedBase=True,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        info = [p.getJointInfo(self.body, j, physicsClientId=client) for j in range(p.getNumJoints(self.body, physicsClientId=client))]
        self.movable = [j for j, i in enumerate(info) if i[2] != p.JOINT_FIXED]  # 7 arm + 2 fingers
        self.lower = [info[j][8] for j in self.movable]
        self.upper = [info[j][9] for j in self.movable]
        self.ranges = [u - lo for lo, u in zip(self.lower, self.upper)]
        for finger in C.FINGER_LINKS:
            p.changeDynamics(self.body, finger, lateralFriction=1.5, spinningFriction=0.01, physicsClientId=client)
        # IK runs on a kinematic twin in its own client: pybullet's IK starts from the joint state,
        # so iterating on the twin (reset to each solution) converges without disturbing the world.
        self.twin_client = p.connect(p.DIRECT)
        self.twin = p.loadURDF(panda_urdf_path(), [0, 0, 0], useFixedBase=True, physicsClientId=self.twin_client)
        self.home()

    def close(self):
        if p.isConnected(self.twin_client):
            p.disconnect(self.twin_client)

    def home(self):
        """Put the joints at the home configuration, gripper open, motors holding it."""
        for j, q in enumerate(C.HOME_JOINTS):
            p.resetJointState(self.body, j, q, physicsClientId=self.client)
        for j in C.FINGER_JOINTS:
            p.resetJointState(self.body, j, C.FINGER_MAX, physicsClientId=self.client)
        self._last_q = np.array(C.HOME_JOINTS)
        self._set_arm(self._last_q)
        self._set_gripper(C.GRIPPER_OPEN)

    def ik(self, pos, euler) -> np.ndarray:
        """Joint angles (7,) reaching the TCP pose, within the joint limits (null space toward home)."""
        orn = p.getQuaternionFromEuler(euler)
        rest = list(C.HOME_JOINTS) + [C.FINGER_MAX, C.FINGER_MAX]
        low, high = self.lower[: C.NUM_ARM_JOINTS], self.upper[: C.NUM_ARM_JOINTS]
        q = self._last_q if self._last_q is not None else self.joint_angles()
        for _ in range(C.IK_OUTER_ITERATIONS):
            for j, qj in enumerate(q):
                p.resetJointState(self.twin, j, qj, physicsClientId=self.twin_client)
            sol = p.calculateInverseKinematics(
                self.twin, C.TCP_LINK, list(pos), orn,
                lowerLimits=self.lower, upperLimits=self.upper, jointRanges=self.ranges, restPoses=rest,
                maxNumIterations=C.IK_ITERATIONS, residualThreshold=C.IK_RESIDUAL, physicsClientId=self.twin_client)
            q = np.clip(np.asarray(sol[: C.NUM_ARM_JOINTS]), low, high)
            for j, qj in enumerate(q):
                p.resetJointState(self.twin, j, qj, physicsClientId=self.twin_client)
            reached = p.getLinkState(self.twin, C.TCP_LINK, computeForwardKinematics=True,
                                     physicsClientId=self.twin_client)[4]
            if np.linalg.norm(np.asarray(reached) - pos) < C.IK_TOLERANCE:
                break
        self._last_q = q
        return q

    def drive(self, pos, euler, gripper: float):
        """Motor targets toward the TCP pose and gripper command (>= 0 open, < 0 close)."""
        self._set_arm(self.ik(pos, euler))
        self._set_gripper(gripper)

    def _set_arm(self, q):
        p.setJointMotorControlArray(self.body, list(range(C.NUM_ARM_JOINTS)), p.POSITION_CONTROL,
                                    targetPositions=list(q), forces=list(C.ARM_FORCES),
                                    physicsClientId=self.client)

    def _set_gripper(self, gripper: float):
        target = C.FINGER_MAX if gripper >= 0 else 0.0
        p.setJointMotorControlArray(self.body, list(C.FINGER_JOINTS), p.POSITION_CONTROL,
                                    targetPositions=[target, target], forces=[C.FINGER_FORCE] * 2,
                                    physicsClientId=self.client)

    # --- measurements ---------------------------------------------------------------------
    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        state = p.getLinkState(self.body, C.TCP_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(state[4]), np.asarray(p.getEulerFromQuaternion(state[5]))

    def joint_angles(self) -> np.ndarray:
        states = p.getJointStates(self.body, list(range(C.NUM_ARM_JOINTS)), physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def gripper_width(self) -> float:
        states = p.getJointStates(self.body, list(C.FINGER_JOINTS), physicsClientId=self.client)
        return float(states[0][0] + states[1][0])

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Hand position and rotation matrix (3, 3): the gripper camera looks along the hand's z."""
        state = p.getLinkState(self.body, C.HAND_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        rot = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.asarray(state[4]), rot
