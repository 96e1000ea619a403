"""PandaEnv: the 7-DoF Panda tabletop in the CALVIN convention (pybullet DIRECT, no ROS).

    env = PandaEnv(PandaEnvConfig())
    obs = env.reset(seed=3, task="open_drawer")      # samples a start state where the task is possible
    obs, reward, done, info = env.step(np.zeros(7))  # 7-D relative action, see step()
    env.begin_task("turn_on_led")                   # chains: next subtask from the current state

The world is rebuilt on every reset: the same seed gives the same start state and instruction.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bridge.panda import constants as C
from sim_bridge.panda.phrasings import SPLITS, phrasings
from sim_bridge.panda.scene import PandaScene, StartState
from sim_bridge.panda.state import SceneState
from sim_bridge.panda.tasks import TASK_NAMES, make_task, symbolic_of


@dataclass
class PandaObservation:
    """What the robot sees after a reset or a step."""

    rgb_static: np.ndarray | None  # (200, 200, 3) uint8 static camera; None when render=False
    rgb_gripper: np.ndarray | None  # (84, 84, 3) uint8 wrist camera; None when render=False
    proprio: np.ndarray  # (15,) float32, fields in constants.PROPRIO_FIELDS
    instruction: str  # the current subtask's instruction as given to the planner
    low_level_instruction: str  # ground-truth sub-goal (== instruction: each subtask is basic)
    stage: str  # start (first obs of an episode) | transition (first of a later subtask) | regular | stop
    step: int  # control steps since the subtask began
    # (6,) float32 commanded TCP target (xyz, euler xyz) the next action's deltas are added to. The
    # arm lags it (up to 3 cm while moving, more when blocked), and the expert acts on it: a policy
    # that sees only the measured pose must guess that lag.
    target: np.ndarray | None = None


@dataclass
class PandaTaskInfo:
    """The current subtask (field names follow sim_bridge's TaskInfo)."""

    family: str  # task name, e.g. "open_drawer"
    instruction: str
    low_level_instructions: list
    seed: int | None = None
    goal: dict = field(default_factory=dict)  # {"task", "category"}


@dataclass
class PandaEnvConfig:
    """Configuration of the Panda simulator."""

    render: bool = True  # render both cameras every step (False: proprio only, for fast experts)
    static_size: int = C.STATIC_SIZE  # static camera side in pixels (square)
    gripper_size: int = C.GRIPPER_SIZE  # wrist camera side in pixels (square)
    max_steps: int = C.MAX_SUBTASK_STEPS  # step limit of one subtask
    task: str = "open_drawer"  # task used when reset() gets none
    split: str = "train"  # instruction phrasings: "train" or the evaluation-only "eval"
    random_phrasing: bool = True  # sample a phrasing per subtask (False: always the canonical one)
    full_meshes: bool = False  # render the original high-poly Panda visuals (slow; speed baseline)

    def __post_init__(self):
        for name in ("static_size", "gripper_size", "max_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.task not in TASK_NAMES:
            raise ValueError(f"unknown panda task {self.task!r}; valid: {', '.join(TASK_NAMES)}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")


def validate_action(action) -> np.ndarray:
    """The action as a (7,) float64 array, or ValueError naming the bad value."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != (C.ACTION_DIM,):
        raise ValueError(f"action must have shape (7,) (dpos xyz, deuler xyz, gripper), got shape {arr.shape}: {action!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr.tolist()!r}")
    return arr


def scale_action(action: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """(Δposition m, Δeuler rad, gripper ±1, clipped) from a validated action in [-1, 1]."""
    clipped_action = np.clip(action, -1.0, 1.0)
    clipped = bool(np.any(clipped_action != action))
    gripper = C.GRIPPER_OPEN if clipped_action[6] >= 0 else C.GRIPPER_CLOSE
    return clipped_action[:3] * C.POSITION_SCALE, clipped_action[3:6] * C.EULER_SCALE, gripper, clipped


class PandaEnv:
    """A Panda on a desk with three blocks, a drawer, a sliding door, a button + LED, a switch + bulb."""

    def __init__(self, config: PandaEnvConfig | None = None):
        self.config = config or PandaEnvConfig()
        self.scene = PandaScene(self.config.full_meshes)
        self.task = None
        self.task_info: PandaTaskInfo | None = None
        self.rng = np.random.default_rng(0)
        self.start_state: SceneState | None = None
        self._next_seed = 0
        self._step = 0
        self._clip_count = 0
        self._gripper = C.GRIPPER_OPEN
        self.target_pos = np.array(C.HOME_TCP)
        self.target_euler = np.array(C.DOWN_EULER)
        self._stage = "start"
        self._done = True

    def close(self):
        self.scene.close()

    # --- episodes -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, task: str | None = None, start: StartState | None = None) -> PandaObservation:
        """Build the world from `start` (or one sampled from `seed` where `task` is possible)."""
        from sim_bridge.panda.chains import sample_start_for_task  # chains imports this module

        task = self.config.task if task is None else task
        make_task(task)  # validates the name
        if seed is None:
            seed, self._next_seed = self._next_seed, self._next_seed + 1
        self.rng = np.random.default_rng(seed)
        if start is None:
            start = sample_start_for_task(self.rng, task)
        self.scene.build(start)
        self.target_pos = np.array(C.HOME_TCP)
        self.target_euler = np.array(C.DOWN_EULER)
        self._gripper = C.GRIPPER_OPEN
        self.scene.robot.drive(self.target_pos, self.target_euler, self._gripper)
        self.scene.step_physics(C.SETTLE_STEPS)
        self._clip_count = 0
        self.seed = seed
        return self.begin_task(task, stage="start")

    def begin_task(self, task: str, stage: str = "transition") -> PandaObservation:
        """Start subtask `task` from the current state (its success compares against this state)."""
        self.task = make_task(task)
        options = phrasings(task, self.config.split)
        instruction = options[int(self.rng.integers(len(options)))] if self.config.random_phrasing else options[0]
        self.task_info = PandaTaskInfo(task, instruction, [instruction], getattr(self, "seed", None),
                                       {"task": task, "category": self.task.category})
        self._step = 0
        self._stage = stage
        self._done = False
        self.start_state = self.scene.snapshot()
        return self._observation()

    def step(self, action):
        """Apply a 7-D relative action: Δpos×0.02 m, Δeuler×0.05 rad (inputs clipped to [-1, 1]), gripper sign."""
        if self.task is None:
            raise RuntimeError("call reset() before step()")
        dpos, deuler, gripper, clipped = scale_action(validate_action(action))
        self._clip_count += int(clipped)
        self.target_pos = np.clip(self.target_pos + dpos, C.TARGET_LOW, C.TARGET_HIGH)
        self.target_euler = self.target_euler + deuler
        self._gripper = gripper
        self.scene.robot.drive(self.target_pos, self.target_euler, gripper)
        self.scene.step_physics()
        self._step += 1
        now = self.scene.snapshot(self._step)
        success = self.task.success(self.start_state, now)
        self._done = success or self._step >= self.config.max_steps
        self._stage = "stop" if self._done else "regular"
        info = {"success": success, "clipped": clipped, "clip_count": self._clip_count, "step": self._step,
                "low_level_instruction": self.task_info.instruction, "stage": self._stage,
                "task": self.task.name}
        return self._observation(now), float(success), self._done, info

    # --- reading --------------------------------------------------------------------------
    def state(self) -> SceneState:
        """Privileged scene state (for experts, success checks and tests)."""
        return self.scene.snapshot(self._step)

    def symbolic(self):
        return symbolic_of(self.state())

    def proprio(self, state: SceneState | None = None) -> np.ndarray:
        state = state or self.state()
        joints = self.scene.robot.joint_angles()
        return np.concatenate([state.tcp_pos, state.tcp_euler, [state.gripper_width], joints,
                               [self._gripper]]).astype(np.float32)  # (15,)

    def _observation(self, state: SceneState | None = None) -> PandaObservation:
        static = gripper = None
        if self.config.render:
            static = self.scene.render_static(self.config.static_size)
            gripper = self.scene.render_gripper(self.config.gripper_size)
        text = self.task_info.instruction
        target = np.concatenate([self.target_pos, self.target_euler]).astype(np.float32)  # (6,)
        return PandaObservation(static, gripper, self.proprio(state), text, text, self._stage, self._step, target)
