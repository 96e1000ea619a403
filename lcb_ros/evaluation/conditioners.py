"""The methods compared by `lcb eval`: each turns (observation, request) into the policy's latent.

A conditioner is the only thing that differs between methods; env, policy and loop are shared,
so a difference in success is a difference in the interface between planner and policy.
    oracle-language  ground-truth low-level instruction -> text encoder      (the paper's "LangTable")
    lcb              planner (LoRA + <ACT>) -> z_ACT                           (the method)
    finetuned-llm    planner fine-tuned to write the instruction -> text encoder
    frozen-llm       base LLM prompted few-shot with the scene -> text encoder
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHODS = ("oracle-language", "frozen-llm", "finetuned-llm", "lcb")


@dataclass
class Plan:
    latent: np.ndarray | None  # (latent_dim,) float32, None = nothing to act on
    text: str  # what the planner said (empty for the oracle)


class OracleLanguage:
    """The simulator's ground-truth sub-goal, re-read every step (it is privileged, and free), or
    with every_step=False at the planner's update period, as a perfect planner would send it."""

    name = "oracle-language"

    def __init__(self, encoder, every_step: bool = True):
        self.encoder, self.every_step = encoder, every_step

    def reset(self, task_info, request: str, scene: str = "") -> None:
        pass

    def plan(self, obs, request: str) -> Plan:
        return Plan(self.encoder.encode_one(obs.low_level_instruction), "")


class LCBConditioner:
    """z_ACT from the planner's <ACT> token; no latent when the planner does not act.

    The user turn is built by `chat_data.request_message`, exactly as planner_node builds it.
    """

    name = "lcb"
    every_step = False

    def __init__(self, planner, mode: str = "short"):
        self.planner, self.mode = planner, mode
        self.family, self.previous_reply = None, None

    def reset(self, task_info, request: str, scene: str = "") -> None:
        self.family, self.previous_reply = task_info.family, None

    def plan(self, obs, request: str) -> Plan:
        from lcb_ros.chat_data import request_message

        content = request_message(self.family, request, self.previous_reply,
                                  sort_previous_step=self.planner.config.sort_previous_step)
        result = self.planner.plan(obs.rgb, [{"role": "user", "content": content}], mode=self.mode)
        self.previous_reply = result.text
        return Plan(result.z_act, result.text)


class TextPlannerConditioner:
    """An LLM writes the policy's instruction as text; the policy's text encoder embeds it.

    Used for both language baselines: the LLM fine-tuned to emit the exact instruction
    (finetuned-llm), and the base LLM prompted few-shot (frozen-llm). `write(obs, request)`
    returns the instruction text; an empty answer gives no latent (the policy holds).
    """

    every_step = False

    def __init__(self, name: str, writer, encoder):
        self.name, self.writer, self.encoder = name, writer, encoder

    def reset(self, task_info, request: str, scene: str = "") -> None:
        self.writer.reset(task_info, scene)

    def plan(self, obs, request: str) -> Plan:
        text = self.writer.write(obs, request).strip()
        return Plan(self.encoder.encode_one(text) if text else None, text)
