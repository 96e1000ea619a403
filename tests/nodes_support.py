"""Shared set-up for the node tests: an isolated ROS context, manual spinning, tiny cores.

Each test session uses its own ROS_DOMAIN_ID (from the pid) so concurrent test runs on this
machine do not hear each other.
"""
from __future__ import annotations

import os
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

SMALL_CAMERA = {"image_width": 64, "image_height": 36}   # 16:9 like the real 320x180, cheap to render


def params(**values) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in values.items()]


class Graph:
    """A private rclpy context with one executor; add nodes, spin until a condition holds."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []

    def add(self, node_cls, *args, overrides=None, **kwargs):
        node = node_cls(*args, context=self.context, parameter_overrides=overrides or [], **kwargs)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def probe(self, name="probe"):
        node = rclpy.create_node(name, context=self.context)
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def remove(self, node):
        self.executor.remove_node(node)
        self.nodes.remove(node)
        if hasattr(node, "close"):
            node.close()
        node.destroy_node()

    def spin_until(self, cond, timeout=10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(cond())

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        for node in list(self.nodes):
            self.remove(node)
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def tiny_runner(latent_timeout: float = 10.0, **policy_overrides):
    import torch

    from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig

    torch.manual_seed(0)
    return PolicyRunner(PolicyModel(PolicyConfig.tiny(**policy_overrides)),
                        PolicyRunnerConfig(latent_timeout=latent_timeout))


def tiny_planner(tmp_dir):
    """A tiny LCB planner (2-layer Llama, real tokenizer) trained for a few steps to answer
    "Sure, <ACT>." in short mode, so it emits a latent like the real one."""
    import torch

    from conftest_planner import make_tiny_llm_dir, tiny_planner_config
    from lcb_ros.planner import Planner
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.prompting import pad_batch, training_example

    torch.manual_seed(0)
    model = LCBPlanner.build(tiny_planner_config(make_tiny_llm_dir(tmp_dir)))
    cfg = model.config
    turns = [{"role": "user", "content": "Can you push the red moon to the blue cube?"},
             {"role": "assistant", "content": cfg.short_draft}]
    ex = training_example(model.tokenizer, cfg.system_prompt("short"), turns, cfg.num_image_tokens,
                          cfg.max_prompt_tokens)
    batch = pad_batch([ex], model.tokenizer.pad_token_id)
    images = torch.rand(1, 3, cfg.image_height, cfg.image_width)
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-2)
    for _ in range(40):
        loss = model(batch["input_ids"], batch["attention_mask"], images, batch["labels"])["lm_loss"]
        loss.backward()
        opt.step()
        opt.zero_grad()
    return Planner(model)
