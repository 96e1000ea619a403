"""PolicyRunner: one observation + the newest latent -> one safe action, at control rate.

The runner is what the policy node (and in-process evaluation) calls every control step. It owns
the pieces of state a single forward pass cannot: the effector history, the goal memory (the goal
head's prediction on the first frame of the current instruction, for policies trained with it),
and the decision to *hold* (zero motion) when the latent is missing, stale, or not finite. Holding instead of acting on an old
goal is the safety rule of the two-rate design: the planner may be slow, the policy never guesses.
A policy with `goal_reached_radius` also says when its goal head sees the block at the goal, so a
runtime can ask the planner for the next step then rather than at its fixed period.
"""
from __future__ import annotations

import math
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lcb_ros.image_ops import resize_rgb
from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.modeling_policy import PolicyModel


@dataclass
class PolicyRunnerConfig:
    """Run-time behaviour of PolicyRunner (not saved with the weights)."""

    # Latents older than this (seconds, as measured by the caller's clock) are stale -> hold.
    latent_timeout: float = 10.0
    # torch device for inference.
    device: str = "cpu"
    # torch intra-op threads for inference; 0 = leave torch's setting alone. One thread is
    # fastest at batch 1 for this small network and leaves the other core to the simulator.
    # Note torch.set_num_threads is process-wide: pass 0 when the runner shares a training process.
    num_threads: int = 1
    # Goal memory: a latent whose cosine to the one the memory was taken with (both standardised
    # as the policy sees them) is below this counts as a new instruction, and the memory is taken
    # again on the current frame. The same instruction re-planned on a new frame stays above it.
    reanchor_cosine: float = 0.9
    # Run the network as a frozen TorchScript trace on CPU (traced at the first step of each input
    # layout: with or without goal memory, with or without a given goal). The same actions to
    # float rounding, with less Python overhead per step (benchmarks/policy_latency.py measures
    # both). The policy node turns it on; off here because the trace keeps the weights of its
    # moment (a model trained further needs a new runner). TorchScript is deprecated in torch
    # 2.13: if tracing fails, the runner warns once and runs eager.
    trace: bool = False
    # Keep the block and goal points the action head acted on in `last_goal` at each acting step
    # (the goal head's, or act's `goal` when given; before the policy's goal_box clamp, if any);
    # benchmarks compare them with the expert's.
    # Off in the node, where nothing reads them.
    record_goal: bool = False

    def __post_init__(self):
        if not (self.latent_timeout > 0 and math.isfinite(self.latent_timeout)):
            raise ValueError(f"latent_timeout must be a positive finite number of seconds, "
                             f"got {self.latent_timeout!r}")
        if self.num_threads < 0:
            raise ValueError(f"num_threads must be >= 0, got {self.num_threads}")
        if not -1.0 <= self.reanchor_cosine <= 1.0:
            raise ValueError(f"reanchor_cosine must be in [-1, 1], got {self.reanchor_cosine!r}")


@dataclass
class ActResult:
    """What act() decided: action (action_dim,) float32, held (zero action?), reason."""

    action: np.ndarray
    held: bool
    reason: str  # "ok" | "no_latent" | "stale_latent" | "non_finite_latent"
    # the goal head sees its block at the goal (policies with goal_reached_radius; never when held)
    goal_reached: bool = False


def _get(obs, key):
    if isinstance(obs, dict):
        if key not in obs:
            raise ValueError(f"observation is missing {key!r}; has {sorted(obs)}")
        return obs[key]
    if not hasattr(obs, key):
        raise ValueError(f"observation {type(obs).__name__} has no field {key!r}")
    return getattr(obs, key)


class LatentRunner:
    """What every robot's runner shares: construction from a checkpoint, sizes, and the hold rules
    (`usable_latent`). Subclasses name their `model_class` and implement reset() and act()."""

    model_class: type = None

    def __init__(self, model, config: PolicyRunnerConfig | None = None):
        self.config = config or PolicyRunnerConfig()
        if self.config.num_threads:
            torch.set_num_threads(self.config.num_threads)
        self.model = model.to(self.config.device).eval()
        self.policy_config = model.config

    @classmethod
    def from_pretrained(cls, directory: str | Path, **runner_kwargs):
        config = PolicyRunnerConfig(**runner_kwargs)
        return cls(cls.model_class.from_pretrained(directory, device=config.device), config)

    @property
    def latent_dim(self) -> int:
        return self.policy_config.latent_dim

    @property
    def action_dim(self) -> int:
        return self.policy_config.action_dim

    def usable_latent(self, latent, latent_age: float | None) -> tuple[np.ndarray | None, str]:
        """(z (latent_dim,) float32, "ok"), or (None, why the policy must hold): "no_latent",
        "stale_latent" (older than latent_timeout) or "non_finite_latent". A latent of the wrong
        size or an invalid age is a caller's bug: ValueError naming the value."""
        if latent is None:
            return None, "no_latent"
        z = np.asarray(latent, np.float32).reshape(-1)
        if z.shape != (self.latent_dim,):
            raise ValueError(f"latent must have {self.latent_dim} values, got shape "
                             f"{np.asarray(latent).shape}")
        if latent_age is not None:
            if not math.isfinite(latent_age) or latent_age < 0:
                raise ValueError(f"latent_age must be a finite number of seconds >= 0, got {latent_age!r}")
            if latent_age > self.config.latent_timeout:
                return None, "stale_latent"
        if not np.all(np.isfinite(z)):
            return None, "non_finite_latent"
        return z, "ok"


class _PositionalPolicy(torch.nn.Module):
    """PolicyModel.predict / predict_with_goal over fixed tuples of batch and latent-code keys (what
    tracing needs): forward(*batch tensors, *code tensors)."""

    def __init__(self, model: PolicyModel, names: tuple[str, ...], code_names: tuple[str, ...], return_goal: bool):
        super().__init__()
        self.model, self.names, self.code_names, self.return_goal = model, names, code_names, return_goal

    def forward(self, *tensors):
        batch = dict(zip(self.names, tensors))
        code = dict(zip(self.code_names, tensors[len(self.names):])) or None  # None: from batch["latent"]
        return self.model.predict_with_goal(batch, code) if self.return_goal else self.model.predict(batch, code)


def trace_policy(model: PolicyModel, batch: dict, code: dict | None, return_goal: bool):
    """A frozen TorchScript function of the batch's tensors, then the latent code's (each in sorted
    key order) -> what select_action(batch, return_goal, code) returns. Shapes are fixed to these.
    Without a code the trace computes it from batch["latent"] at every call."""
    names, code_names = tuple(sorted(batch)), tuple(sorted(code or {}))
    with torch.inference_mode(), warnings.catch_warnings():
        # The model's shape checks turn into constants: the runner's shapes never change.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", DeprecationWarning)  # chosen knowingly: see PolicyRunnerConfig.trace
        traced = torch.jit.trace(_PositionalPolicy(model, names, code_names, return_goal).eval(),
                                 tuple(batch[n] for n in names) + tuple(code[n] for n in code_names),
                                 check_trace=False)
        # freeze alone: at batch 1, optimize_for_inference's MKLDNN layout conversions cost more
        # than they save (it was slower when the two were timed in one loop on the 2-core CPU).
        return torch.jit.freeze(traced)


class PolicyRunner(LatentRunner):
    """Stateful wrapper: `reset()` at episode start, then `act(obs, latent, latent_age)` per step."""

    model_class = PolicyModel

    def __init__(self, model: PolicyModel, config: PolicyRunnerConfig | None = None):
        super().__init__(model, config)
        self.policy_config: PolicyConfig = model.config
        self._history: deque = deque(maxlen=max(1, self.policy_config.history_length))
        self._memory: torch.Tensor | None = None  # (1, 4) goal head output at the anchor frame
        self._memory_latent: torch.Tensor | None = None  # (latent_dim,) standardised latent then
        self._traced: dict = {}  # (batch keys, return_goal) -> frozen trace (config.trace)
        # model.latent_code of the last latent acted on: z changes at the planner's rate, not the
        # policy's, so what the network computes from z alone is computed once per latent.
        self._code: dict | None = None
        self._code_latent: np.ndarray | None = None
        self.last_goal: np.ndarray | None = None  # (4,) m, with config.record_goal: see act()

    def reset(self) -> None:
        """Forget the effector history, the goal memory and the cached latent code (call at every
        episode start; a model changed in between is read afresh)."""
        self._history.clear()
        self._memory = self._memory_latent = None
        self._code = self._code_latent = None
        self.last_goal = None

    @property
    def goal_memory(self) -> np.ndarray | None:
        """(4,) remembered block xy + goal xy (m) of the current instruction, or None."""
        return None if self._memory is None else self._memory[0].cpu().numpy().copy()

    def _same_instruction(self, z: torch.Tensor) -> bool:
        if self._memory is None:
            return False
        zs = self.model.standardize_latent(z)[0]
        return float(torch.nn.functional.cosine_similarity(zs, self._memory_latent, dim=0)) >= \
            self.config.reanchor_cosine

    def _hold(self, reason: str) -> ActResult:
        return ActResult(np.zeros(self.action_dim, np.float32), True, reason)

    def _prepare(self, obs) -> dict:
        c = self.policy_config
        rgb = np.asarray(_get(obs, "rgb"))
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"obs rgb must be (H, W, 3) uint8, got shape {rgb.shape} dtype {rgb.dtype}")
        rgb = resize_rgb(rgb, c.image_width, c.image_height)
        ee = np.asarray(_get(obs, "effector_xy"), np.float32)
        target = np.asarray(_get(obs, "effector_target_xy"), np.float32)
        for name, v in (("effector_xy", ee), ("effector_target_xy", target)):
            if v.shape != (2,) or not np.all(np.isfinite(v)):
                raise ValueError(f"obs {name} must be 2 finite numbers, got {v!r}")
        # History = effector_xy at t-1..t-k; before k steps have passed the first position repeats
        # (the dataset pads the same way).
        past = list(self._history)[::-1]                                   # newest first
        if not past:
            past = [ee]
        hist = [past[min(i, len(past) - 1)] for i in range(c.history_length)]
        self._history.append(ee.copy())
        dev = self.config.device
        batch = {
            "rgb": torch.from_numpy(np.array(rgb, copy=True))[None].to(dev),       # (1, H, W, 3)
            "effector_xy": torch.from_numpy(ee)[None].to(dev),                      # (1, 2)
            "effector_target_xy": torch.from_numpy(target)[None].to(dev),           # (1, 2)
        }
        if c.history_length:
            batch["effector_history"] = torch.from_numpy(np.stack(hist))[None].to(dev)  # (1, k, 2)
        return batch

    def act(self, obs, latent, latent_age: float | None = None, goal=None) -> ActResult:
        """One control step. obs: dict (or Observation) with rgb, effector_xy, effector_target_xy.

        latent: (latent_dim,) array or None; latent_age: seconds since the latent was produced
        (None = fresh). Missing/stale/non-finite latent -> held zero action. The history is
        updated either way, so it reflects the real motion when acting resumes.
        goal: optional (4,) block xy + goal xy (m) used in place of the goal head's prediction
        (policies with a goal head; benchmarks/goal_injection.py uses it to test control alone).
        """
        batch = self._prepare(obs)
        z, reason = self.usable_latent(latent, latent_age)
        if z is None:
            return self._hold(reason)
        latent = torch.from_numpy(z)[None].to(self.config.device)                # (1, latent_dim)
        if goal is not None:
            if not self.policy_config.aux_dim:
                raise ValueError("goal given, but this policy has no goal head (aux_dim=0)")
            g = np.asarray(goal, np.float32).reshape(-1)
            if g.shape != (4,):
                raise ValueError(f"goal must be 4 values (block xy, goal xy), got shape {np.asarray(goal).shape}")
            batch["goal_override"] = torch.from_numpy(g)[None].to(self.config.device)  # (1, 4)
        code = self._latent_code(z, latent)
        wants_goal = bool(self.policy_config.aux_dim) and (self.config.record_goal
                                                           or self.policy_config.goal_reached_radius > 0)
        if not self.policy_config.goal_memory:
            if not wants_goal:
                action = self._network(batch, code, False)[0].cpu().numpy().astype(np.float32)
                return ActResult(action, False, "ok")
            actions, predicted = self._network(batch, code, True)
        else:
            same_instruction = self._same_instruction(latent)
            if same_instruction:
                batch["goal_memory"] = self._memory
            actions, predicted = self._network(batch, code, True)
            if not same_instruction:  # a new instruction: this frame is its first
                self._memory = predicted
                self._memory_latent = self.model.standardize_latent(latent)[0]
        points = predicted[0].cpu().numpy().astype(np.float32)            # (4,) block xy, goal xy (m)
        if self.config.record_goal:
            self.last_goal = points
        return ActResult(actions[0].cpu().numpy().astype(np.float32), False, "ok", self.goal_reached(points))

    def goal_reached(self, points: np.ndarray) -> bool:
        """Is the block point of `points` (4,) (block xy, goal xy, metres) within the policy's
        goal_reached_radius of its goal point, clamped into goal_box as the controller reads it?"""
        c = self.policy_config
        if not c.goal_reached_radius:
            return False
        goal = points[2:4]
        if c.goal_box is not None:
            (x_min, x_max), (y_min, y_max) = c.goal_box
            goal = (min(max(goal[0], x_min), x_max), min(max(goal[1], y_min), y_max))
        return math.hypot(points[0] - goal[0], points[1] - goal[1]) < c.goal_reached_radius

    def _latent_code(self, z: np.ndarray, latent: torch.Tensor) -> dict:
        """model.latent_code(latent), reused while z is the same array of values."""
        if self._code_latent is None or not np.array_equal(z, self._code_latent):
            with torch.inference_mode():
                self._code = self.model.latent_code(latent)
            self._code_latent = z.copy()
        return self._code

    def _network(self, batch: dict, code: dict, return_goal: bool):
        """model.select_action(batch, return_goal, code), through a frozen trace when config.trace on CPU."""
        if not (self.config.trace and self.config.device == "cpu"):
            return self.model.select_action(batch, return_goal=return_goal, code=code)
        key = (tuple(sorted(batch)), return_goal)
        if key not in self._traced:
            try:
                self._traced[key] = trace_policy(self.model, batch, code, return_goal)
            except Exception as err:  # noqa: BLE001 -- any tracing failure: eager is always correct
                warnings.warn(f"PolicyRunner: tracing the policy failed ({type(err).__name__}: {err}); "
                              f"running eager from now on", RuntimeWarning, stacklevel=2)
                self.config.trace = False
                return self.model.select_action(batch, return_goal=return_goal, code=code)
        with torch.inference_mode():
            return self._traced[key](*(batch[n] for n in key[0]), *(code[n] for n in sorted(code)))
