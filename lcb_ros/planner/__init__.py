"""The LCB planner f_φ: base LLM + `<ACT>` token + LoRA + vision encoder/projector -> z_ACT.

    from lcb_ros.planner import Planner
    planner = Planner.from_pretrained()          # lcb_ros/checkpoints/default/planner
    r = planner.plan(rgb, [{"role": "user", "content": "Can you push the red moon to the blue cube?"}])
    r.text, r.z_act (latent_dim,) or None, r.timings

Importing this package is light; torch / transformers load with the submodules.
"""
from .configuration_planner import PlannerConfig
from .tokens import ACT_TOKEN, IMAGE_TOKEN

__all__ = ["PlannerConfig", "ACT_TOKEN", "IMAGE_TOKEN", "Planner", "PlanResult", "LCBPlanner"]


def __getattr__(name):
    if name in ("Planner", "PlanResult"):
        from . import inference
        return getattr(inference, name)
    if name == "LCBPlanner":
        from .modeling_planner import LCBPlanner
        return LCBPlanner
    raise AttributeError(name)
