"""PushingEnv: the Language-Table-style tabletop pushing simulator (pybullet DIRECT, no ROS).

    env = PushingEnv(PushingEnvConfig(num_blocks=8))
    obs = env.reset(seed=3, family="block_to_block")
    obs, reward, done, info = env.step(np.array([0.02, -0.01]))

The world is rebuilt on every reset, so the same seed gives the same scene, instruction and
(with a deterministic expert) the same trajectory, whatever ran before in the process.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge import constants as C
from sim_bridge.block_shapes import footprint_polygon, polygons_overlap
from sim_bridge.env_types import Observation, SceneState, TaskInfo
from sim_bridge.scene_builder import SceneBuilder
from sim_bridge.tasks import BoardRejected, make_task

MAX_RESET_TRIES = 200


@dataclass
class PushingEnvConfig:
    """Configuration of the pushing simulator."""

    num_blocks: int = 8  # 4 or 8 (the benchmark's block sets)
    image_width: int = C.IMAGE_WIDTH  # rendered camera width in pixels
    image_height: int = C.IMAGE_HEIGHT  # rendered camera height in pixels
    family: str = "block_to_block"  # task family used when reset() gets none
    max_steps: int = C.MAX_EPISODE_STEPS  # episode step limit (sort uses its own budget if larger)
    render: bool = True  # render rgb on every step (False leaves a black frame: fast experts)
    # sort's corners for a request that names none: "cheapest" (the benchmark) or "fixed"
    # (C.SORT_FIXED_ASSIGNMENT, for planner training data; sim_bridge.tasks.higher.Sort)
    sort_unnamed: str = "cheapest"

    def __post_init__(self):
        if self.num_blocks not in C.BLOCK_SETS:
            raise ValueError(f"num_blocks must be one of {sorted(C.BLOCK_SETS)}, got {self.num_blocks!r}")
        for name in ("image_width", "image_height", "max_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or value <= 0:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.family not in C.FAMILIES:
            raise ValueError(f"unknown family {self.family!r}; valid: {', '.join(C.FAMILIES)}")
        if self.sort_unnamed not in C.SORT_UNNAMED:
            raise ValueError(f"sort_unnamed must be one of {C.SORT_UNNAMED}, got {self.sort_unnamed!r}")


def validate_action(action) -> np.ndarray:
    """Return the action as a (2,) float64 array, or raise ValueError naming the bad value."""
    arr = np.asarray(action, dtype=np.float64)
    if arr.shape != (2,):
        raise ValueError(f"action must have shape (2,) (dx, dy in metres), got shape {arr.shape}: {action!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action must be finite, got {arr.tolist()!r}")
    return arr


class PushingEnv:
    """Blocks on a board, a cylinder effector driven by Δxy position targets at 10 Hz."""

    def __init__(self, config: PushingEnvConfig | None = None):
        self.config = config or PushingEnvConfig()
        self.scene = SceneBuilder(self.config.image_width, self.config.image_height)
        self.block_names = list(C.BLOCK_SETS[self.config.num_blocks])
        self.task = None
        self.task_info: TaskInfo | None = None
        self.rng = np.random.default_rng(0)
        self._next_seed = 0
        self._step = 0
        self._clip_count = 0
        self._target = np.zeros(2)
        self._subgoal_index = 0
        self._done = True
        self._max_steps = self.config.max_steps

    # --- episode ----------------------------------------------------------------------
    def reset(self, seed: int | None = None, family: str | None = None) -> Observation:
        family = self.config.family if family is None else family
        if family not in C.FAMILIES:
            raise ValueError(f"unknown family {family!r}; valid: {', '.join(C.FAMILIES)}")
        if seed is None:
            seed, self._next_seed = self._next_seed, self._next_seed + 1
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        self.rng = np.random.default_rng(int(seed))
        self.task = make_task(family, self.rng, num_blocks=self.config.num_blocks,
                              sort_unnamed=self.config.sort_unnamed)
        for _ in range(MAX_RESET_TRIES):
            self._place_scene()
            try:
                info = self.task.reset(self.state())
            except BoardRejected:
                continue
            break
        else:
            raise RuntimeError(f"no valid {family} board after {MAX_RESET_TRIES} tries (seed {seed})")
        return self._start_episode(info, seed)

    def _start_episode(self, info: TaskInfo, seed: int) -> Observation:
        info.seed = int(seed)
        self.task_info = info
        self._step = 0
        self._clip_count = 0
        self._subgoal_index = self.task.subgoal_index(self.state())
        self._max_steps = max(self.config.max_steps, int(info.goal.get("step_budget", 0)))
        self._done = False
        return self._observation("start")

    def reset_scene(self, blocks: dict, effector_xy, family: str, seed: int = 0, yaws: dict | None = None) -> Observation:
        """Reset to hand-placed blocks ({name: (x, y)} for every block of the set) and effector;
        the task samples its goal from `seed`. Raises ValueError if the task rejects the board."""
        if family not in C.FAMILIES:
            raise ValueError(f"unknown family {family!r}; valid: {', '.join(C.FAMILIES)}")
        if sorted(blocks) != sorted(self.block_names):
            raise ValueError(f"blocks must name exactly {self.block_names}, got {sorted(blocks)}")
        self.rng = np.random.default_rng(int(seed))
        self.task = make_task(family, self.rng, num_blocks=self.config.num_blocks,
                              sort_unnamed=self.config.sort_unnamed)
        yaws = yaws or {}
        self.scene.build(self.block_names, [np.asarray(blocks[n], float) for n in self.block_names],
                         [float(yaws.get(n, 0.0)) for n in self.block_names], np.asarray(effector_xy, float))
        self._target = np.asarray(effector_xy, float).copy()
        self.scene.settle(self._target)
        try:
            info = self.task.reset(self.state())
        except BoardRejected as exc:
            raise ValueError(f"{family} rejects this board: {exc}") from None
        return self._start_episode(info, seed)

    def _place_scene(self) -> None:
        effector = self._sample_xy()
        placed: list[np.ndarray] = []
        yaws: list[float] = []
        polygons: list[np.ndarray] = []
        for name in self.block_names:
            shape = name.split()[1]
            while True:
                xy = self._sample_xy()
                yaw = float(self.rng.uniform(-np.pi, np.pi))
                if np.linalg.norm(xy - effector) < C.MIN_EFFECTOR_CLEARANCE:
                    continue
                poly = footprint_polygon(shape, xy, yaw)
                if any(polygons_overlap(poly, q, C.BLOCK_PLACEMENT_GAP) for q in polygons):
                    continue
                placed.append(xy)
                yaws.append(yaw)
                polygons.append(poly)
                break
        self.scene.build(self.block_names, placed, yaws, effector)
        self._target = effector.copy()
        self.scene.settle(self._target)

    def _sample_xy(self) -> np.ndarray:
        return np.array([
            self.rng.uniform(C.SAMPLE_X_MIN, C.SAMPLE_X_MAX),
            self.rng.uniform(C.SAMPLE_Y_MIN, C.SAMPLE_Y_MAX),
        ])

    def step(self, action):
        if self.task is None:
            raise RuntimeError("call reset() before step()")
        if self._done:
            raise RuntimeError("episode is over (done was returned); call reset()")
        arr = validate_action(action)
        clipped_action = np.clip(arr, -C.MAX_DELTA, C.MAX_DELTA)
        clipped = bool(np.any(clipped_action != arr))
        self._clip_count += int(clipped)
        target = self._target + clipped_action
        self._target = np.array([np.clip(target[0], C.X_MIN, C.X_MAX), np.clip(target[1], C.Y_MIN, C.Y_MAX)])
        self.scene.drive(self._target, C.PHYSICS_STEPS_PER_CONTROL)
        self._step += 1

        state = self.state()
        reward, success = self.task.reward(state)
        index = self.task.subgoal_index(state)
        timeout = self._step >= self._max_steps
        if success:
            stage = "stop"
        elif index != self._subgoal_index:
            stage = "transition"
        else:
            stage = "regular"
        self._subgoal_index = index
        self._done = bool(success or timeout)
        obs = self._observation(stage)
        info = {
            "success": bool(success),
            "timeout": bool(timeout and not success),
            "clipped": clipped,
            "clip_count": self._clip_count,
            "step": self._step,
            "low_level_instruction": obs.low_level_instruction,
            "stage": stage,
        }
        return obs, float(reward), self._done, info

    # --- state ------------------------------------------------------------------------
    def state(self) -> SceneState:
        return SceneState(
            blocks=self.block_positions_array(),
            effector_xy=self.scene.effector_xy(),
            effector_target_xy=self._target.copy(),
            step=self._step,
        )

    def block_positions_array(self) -> dict[str, np.ndarray]:
        return {name: self.scene.block_xy(name) for name in self.block_names}

    def block_slots(self) -> np.ndarray:
        """(8, 2) float32: xy of each block of the 8-block set in constants.BLOCKS_8 order, NaN for
        blocks not on the table (the policy's per-block detection target)."""
        out = np.full((len(C.BLOCKS_8), 2), np.nan, np.float32)
        for i, name in enumerate(C.BLOCKS_8):
            if name in self.block_names:
                out[i] = self.scene.block_xy(name)
        return out

    def block_positions(self) -> dict[str, tuple[float, float]]:
        """Block name -> (x, y) in metres."""
        return {name: (float(xy[0]), float(xy[1])) for name, xy in self.block_positions_array().items()}

    def describe_scene(self) -> str:
        """One line per block: its name and coarse board location (for text-only prompts)."""
        lines = [f"the {name} is at the {coarse_location(xy)}" for name, xy in self.block_positions_array().items()]
        return "; ".join(lines) + "."

    @property
    def max_steps(self) -> int:
        return self._max_steps

    @property
    def step_count(self) -> int:
        return self._step

    def _observation(self, stage: str) -> Observation:
        rgb = self.scene.render() if self.config.render else np.zeros(
            (self.config.image_height, self.config.image_width, 3), np.uint8)
        return Observation(
            rgb=rgb,
            effector_xy=self.scene.effector_xy().astype(np.float32),
            effector_target_xy=self._target.astype(np.float32),
            instruction=self.task_info.instruction,
            low_level_instruction=self.task.low_level_instruction(self._subgoal_index),
            stage=stage,
            step=self._step,
        )

    def close(self) -> None:
        self.scene.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass


def coarse_location(xy) -> str:
    """Board third along each axis: 'top left', 'center', 'bottom right', ..."""
    x, y = float(xy[0]), float(xy[1])
    span_x, span_y = (C.X_MAX - C.X_MIN) / 3, (C.Y_MAX - C.Y_MIN) / 3
    row = "top" if x < C.X_MIN + span_x else ("bottom" if x > C.X_MAX - span_x else "")
    col = "left" if y < C.Y_MIN + span_y else ("right" if y > C.Y_MAX - span_y else "")
    name = " ".join(p for p in (row, col) if p)
    return name if name else "center"
