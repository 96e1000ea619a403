"""`lcb eval --ros` runs exactly the in-process episode list through the ROS nodes."""
import os

import pytest

from lcb_ros.evaluation.loop import EvalConfig, episode_specs
from lcb_ros.evaluation.ros_eval import evaluate_ros
from lcb_ros.runtime.ros_env import pick_domain_id
from test_runtime_launch import CAMERA, tiny_checkpoint  # noqa: F401  (fixture)


def test_ros_eval_rejects_methods_without_a_node(tmp_path):
    cfg = EvalConfig(families=("separate",), episodes=1)
    with pytest.raises(ValueError, match="oracle-language"):
        evaluate_ros(cfg, ["oracle-language"], tmp_path)


def test_ros_eval_runs_the_in_process_seeds_and_reports_them(tmp_path, tiny_checkpoint):  # noqa: F811
    cfg = EvalConfig(families=("point_to_block", "separate"), episodes=1, max_steps=8, replan_every=4)
    camera = list(CAMERA)
    results = evaluate_ros(cfg, ["lcb"], tiny_checkpoint, progress=lambda _: None, real_time_factor=3.0,
                           out_dir=str(tmp_path / "runs"), domain_id=pick_domain_id(seed=os.getpid() + 41),
                           extra_params={"sim_bridge_node": camera, "policy_node": camera,
                                         "planner_node": camera})
    ran = [(e["family"], e["seed"]) for e in results["episodes"]["lcb"]]
    assert ran == episode_specs(cfg)
    for fam in cfg.families:
        assert results["lcb"][fam]["episodes"] == 1
    assert 1 <= results["episodes"]["lcb"][0]["steps"] <= 8
    # each episode's plans and goal events, counted in its bag (this tiny policy never reaches a goal)
    assert all(e["plans"] >= 1 and e["goal_events"] == 0 for e in results["episodes"]["lcb"])
    assert results["config"]["ros"] is True
    assert set(results["lcb"]["ros"]["rates_hz"]) == {"sim_bridge", "policy", "planner"}
