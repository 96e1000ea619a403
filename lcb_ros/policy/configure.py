"""`lcb train configure-policy`: a trained policy with PolicyConfig fields changed, weights untouched.

For the fields that change what the network computes from the same weights (goal_box,
action_clip): an ablation or a shipped setting is then a checkpoint a command made, not a
hand-edited config.json. A field that changes the network's shape is refused (the weights would
not load), and so is one the config does not have; each change is appended to the config's
notes ("configured"), so the record of how a shipped policy came to be stays whole.
"""
from __future__ import annotations

from pathlib import Path


def configure_policy(source: str | Path, out: str | Path, changes: dict) -> Path:
    """Write the policy at `source` to `out` with `changes` applied to its config; returns `out`."""
    from lcb_ros.policy import PolicyConfig, PolicyModel
    from lcb_ros.training import config_checks as checks

    checks.checkpoint_dir("policy", str(source))
    checks.output_dir(str(out), str(source), "policy")
    if not changes:
        raise ValueError("no fields to change: give at least one KEY=VALUE")
    PolicyConfig.check_fields(changes)
    if "notes" in changes:
        raise ValueError("notes are written by the commands that make a checkpoint; they cannot be set")
    model = PolicyModel.from_pretrained(source)
    settings = dict(model.config.to_dict(), **changes)
    # every configuration in order: a shipped policy configured twice keeps both records
    earlier = model.config.notes.get("configured", [])
    earlier = [earlier] if isinstance(earlier, dict) else list(earlier)
    settings["notes"] = dict(model.config.notes, configured=earlier + [{"from": str(source), "set": changes}])
    changed = PolicyModel(PolicyConfig.from_dict(settings))
    try:
        changed.load_state_dict(model.state_dict(), strict=True)
    except RuntimeError:
        raise ValueError(f"{sorted(changes)} change the network's shape: the weights of {source} "
                         f"cannot be kept; train a new policy instead") from None
    changed.eval().save_pretrained(Path(out))
    return Path(out)
