"""The language-conditioned policy π_θ(o_t, z) and its run-time wrapper.

    from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner
    runner = PolicyRunner.from_pretrained("lcb_ros/checkpoints/default/policy")
    result = runner.act(obs, latent, latent_age)     # .action .held .reason

Importing this package imports torch.
"""
from pathlib import Path

from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.modeling_policy import PolicyModel
from lcb_ros.policy.runner import ActResult, PolicyRunner, PolicyRunnerConfig

DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "checkpoints" / "default" / "policy"

__all__ = ["PolicyConfig", "PolicyModel", "PolicyRunner", "PolicyRunnerConfig", "ActResult",
           "DEFAULT_CHECKPOINT"]
