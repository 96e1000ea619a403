"""`lcb eval report` on Panda chain results: the CALVIN table and the paired comparison a user reads."""
import json

import pytest

from lcb_ros.evaluation.chains import summarise_chains
from lcb_ros.evaluation.report import write_report


def chain(seed, outcomes, tasks=("open_drawer", "turn_on_led", "lift_red_block", "push_red_block_left",
                                 "move_slider_left")):
    subtasks = [{"task": t, "success": ok, "steps": 60 if ok else 360} for t, ok in zip(tasks, outcomes)]
    return {"seed": seed, "tasks": list(tasks), "subtasks": subtasks}


def results_file(path, chains, **extra):
    res = {"robot": "panda", "protocol": "chains", "oracle-language": summarise_chains(chains),
           "chains_detail": {"oracle-language": chains}, "config": {"chains": len(chains), "seed": 0}}
    res.update(extra)
    path.write_text(json.dumps(res))
    return path


def test_chain_report_renders_in_a_row_table_per_task_counts_and_plot(tmp_path):
    chains = [chain(0, [True, True, False]), chain(1, [False]), chain(2, [True] * 5)]
    md_path, png_path = write_report(results_file(tmp_path / "run.json", chains, checkpoint="CKPT"))
    md = md_path.read_text()
    # In a row: 2 of 3 chains got >= 1, 2 got >= 2, 1 got 3..5; average (2 + 0 + 5) / 3.
    assert "| oracle-language | 3 | 0.67 | 0.67 | 0.33 | 0.33 | 0.33 | 2.33 |" in md
    assert "| open_drawer | 2/3 |" in md and "| lift_red_block | 1/2 |" in md
    assert "checkpoint: `CKPT`" in md
    assert png_path.stat().st_size > 1000


def test_chain_report_against_another_run_pairs_the_chains_by_seed(tmp_path):
    new = [chain(0, [True, True, False]), chain(1, [False]), chain(2, [True, False])]
    old = [chain(0, [True, False]), chain(1, [False]), chain(2, [True, True, False]), chain(3, [True, True, True, False])]
    here = results_file(tmp_path / "new.json", new)
    there = results_file(tmp_path / "old.json", old)
    md = write_report(here, against=there)[0].read_text()
    # Seeds 0..2 are shared: seed 0 went further (2 > 1), seed 1 as far, seed 2 less far (1 < 2).
    # Over all chains 3/3 vs 6/4; over the shared three alone, 3/3 vs 3/3.
    assert "| oracle-language | 1.00 | 1.50 | -0.50 | 0.67 | 3 | 1.00 / 1.00 | 1 / 1 / 1 |" in md
    assert "`chains`: 3 vs 4" in md


def test_chain_report_refuses_a_pushing_results_file_as_the_comparison(tmp_path):
    here = results_file(tmp_path / "new.json", [chain(0, [True, False])])
    other = tmp_path / "pushing.json"
    other.write_text(json.dumps({"lcb": {"block_to_block": {"success_rate": 0.5}}}))
    with pytest.raises(ValueError, match="protocol None, not 'chains'"):
        write_report(here, against=other)


def test_chain_report_pairs_a_ros_run_with_the_in_process_run_on_its_seeds(tmp_path):
    ros_chains = [chain(0, [True, False]), chain(1, [True, True, False])]
    for c in ros_chains:  # what chain_bag_measurements adds from each chain's bag
        c.update(policy_hz=30.02, sim_hz=30.0, actions=420, statuses=421, latents=0)
    ros = {"robot": "panda", "protocol": "chains", "ros": True, "oracle-language": summarise_chains(ros_chains),
           "chains_detail": {"oracle-language": ros_chains}, "config": {"chains": 2, "ros": True}}
    (tmp_path / "ros.json").write_text(json.dumps(ros))
    in_process = results_file(tmp_path / "inproc.json", [chain(0, [True, False]), chain(1, [True, False]),
                                                          chain(2, [False])])
    md = write_report(tmp_path / "ros.json", against=in_process)[0].read_text()
    # Seed 0 ended the same way; seed 1 went one subtask further through ROS.
    assert "| 2 | 1.50 / 1.00 | 1 / 1 / 0 |" in md
    assert "| oracle-language | 1 | 2 | 30.02 | 30.00 | 420 / 421 | 0 |" in md
