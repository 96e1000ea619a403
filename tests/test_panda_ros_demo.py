"""`lcb demo --robot panda` end to end: separate node processes, one chain, one bag holding both
cameras, the 7-D actions and the latents; the summary is the CALVIN one (tiny untrained policy)."""
import torch

from lcb_ros import bags
from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
from lcb_ros.runtime.panda_demo import PandaDemoConfig, run_panda_demo


def test_one_chain_through_the_nodes_with_a_bag(tmp_path):
    torch.manual_seed(0)
    PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=384)).save_pretrained(tmp_path / "ckpt" / "policy")
    summary = run_panda_demo(PandaDemoConfig(checkpoint=str(tmp_path / "ckpt"), seeds=[4], subtask_steps=12,
                                             out_dir=str(tmp_path / "runs"), timeout_s=300))
    assert summary["chains"] == 1 and set(summary["exit_codes"].values()) == {0}
    chain = summary["chains_detail"][0]
    assert chain["seed"] == 4 and len(chain["tasks"]) == 5 and chain["completed"] == 0
    assert summary["average_length"] == 0.0 and summary["success_in_a_row"]["1"] == 0.0
    # 12 steps of the first subtask (+ the reset observation), every one answered by the policy
    assert chain["statuses"] == 13 and 10 <= chain["actions"] <= 13 and chain["latents"] >= 1
    counts = {name: t["count"] for name, t in bags.read_bag_info(chain["bag"]).topics.items()}
    for name in ("camera/image_raw", "gripper_camera/image_raw", "joint_states", "gripper/state", "arm_action",
                 "planner/act_latent", "task/status", "ee_pose"):
        assert counts.get(name, 0) >= 1, (name, counts)


def test_lcb_demo_robot_panda_dispatches_and_names_a_missing_checkpoint(tmp_path, capsys):
    from lcb_ros.cli import main

    missing = tmp_path / "no_such_checkpoint"
    assert main(["demo", "--robot", "panda", "--checkpoint", str(missing), "--out", str(tmp_path / "runs")]) == 2
    assert str(missing) in capsys.readouterr().out


def test_the_planner_node_expects_the_panda_static_camera():
    from pathlib import Path

    from lcb_ros.runtime.panda_demo import node_params
    from sim_bridge.panda.constants import STATIC_SIZE

    exes, params = node_params(PandaDemoConfig(method="lcb"), Path("/ckpt"))
    assert "planner_node" in exes
    # the node drops frames of another size, so with its pushing defaults it would never plan
    assert {"image_width:=%d" % STATIC_SIZE, "image_height:=%d" % STATIC_SIZE} <= set(params["planner_node"])
    assert "planner_node" not in node_params(PandaDemoConfig(), Path("/ckpt"))[0]


def test_eval_ros_results_keep_each_chain_for_the_report(monkeypatch, tmp_path):
    """`lcb eval --robot panda --ros` stores every chain (outcome, bag rates) per method, the layout
    `lcb eval report --against IN_PROCESS.json` pairs by seed."""
    from lcb_ros.evaluation.chains import ChainEvalConfig
    from lcb_ros.runtime import panda_demo

    seen = []

    def fake_demo(config):
        seen.append(config.seeds)
        detail = [{"seed": s, "completed": 1, "subtasks": [{"task": "open_drawer", "success": True},
                                                            {"task": "turn_on_led", "success": False}],
                   "policy_hz": 30.0} for s in config.seeds]
        return {"chains": len(detail), "success_in_a_row": {str(k): float(k == 1) for k in range(1, 6)},
                "average_length": 1.0, "per_task": {}, "chains_detail": detail,
                "run_dir": "r", "wall_s": 1.0, "startup_s": 0.5}

    monkeypatch.setattr(panda_demo, "run_panda_demo", fake_demo)
    res = panda_demo.evaluate_chains_ros(ChainEvalConfig(chains=2, seed=1), ["oracle-language"], tmp_path,
                                         progress=lambda *_: None)
    assert seen == [[ChainEvalConfig(chains=2, seed=1).seed_for(i) for i in range(2)]]
    assert [c["seed"] for c in res["chains_detail"]["oracle-language"]] == seen[0]
    assert res["ros"] is True and res["oracle-language"]["ros"]["run_dir"] == "r"
