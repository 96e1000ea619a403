"""Success-rate arithmetic, Wilson intervals and the report a user reads."""
import json

import pytest

from lcb_ros.evaluation.report import write_report
from lcb_ros.evaluation.stats import FamilyResult, mean_rate, summarise, wilson_interval


def test_wilson_interval_known_values():
    # 45/50: textbook Wilson 95 % interval is [0.7864, 0.9565].
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(0.7864, abs=1e-4) and hi == pytest.approx(0.9565, abs=1e-4)
    # All successes stays inside [0, 1] and is not degenerate (normal approx would give [1, 1]).
    lo, hi = wilson_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(0.9287, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize("k,n", [(-1, 5), (6, 5), (1, -1)])
def test_wilson_interval_rejects_impossible_counts(k, n):
    with pytest.raises(ValueError, match=f"successes={k}, episodes={n}"):
        wilson_interval(k, n)


def test_summarise_and_unweighted_mean():
    outcomes = [("a", True, 10), ("a", False, 200), ("b", True, 30), ("a", True, 20)]
    res = summarise(outcomes)
    assert list(res) == ["a", "b"]
    assert res["a"] == FamilyResult(episodes=3, successes=2, mean_steps=230 / 3)
    assert res["a"].success_rate == pytest.approx(2 / 3)
    # Unweighted over families (the paper's avg), not pooled over episodes (3/4).
    assert mean_rate(res, ("a", "b")) == pytest.approx((2 / 3 + 1) / 2)
    assert mean_rate(res, ("a", "missing")) is None
    assert res["b"].to_json()["ci95"][1] == 1.0


def test_report_renders_table_and_plot(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    results = {
        "oracle-language": {"block_to_block": fam(44, 50), "separate": fam(47, 50), "mean_lt5": 0.91},
        "lcb": {"block_to_block": fam(45, 50), "reasoning": fam(30, 50), "mean_lt5": None},
        "config": {"episodes": 50, "replan_every": 40},
        "commit": "abc123", "machine": "AMD EPYC, 2 cores, avx2, torch 2.13.0+cpu",
    }
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results))
    md_path, png_path = write_report(path)
    md = md_path.read_text()
    assert "| language-conditioned policy alone (oracle instruction) | 0.88 [" in md
    assert "| LCB (z_ACT) | 0.90 [" in md
    assert "block to block relative location" in md and "reasoning" in md
    assert "0.91" in md and "abc123" in md
    assert "machine: `AMD EPYC, 2 cores, avx2" in md   # the host decides episodes on a rounding edge
    assert png_path.stat().st_size > 5000 and png_path.read_bytes()[:4] == b"\x89PNG"


def test_report_rejects_file_without_results(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"config": {}}))
    with pytest.raises(ValueError, match="bad.json"):
        write_report(path)


def test_report_against_another_run_shows_each_difference_and_episode_agreement(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    eps = lambda wins: [{"family": "separate", "seed": s, "success": w} for s, w in enumerate(wins)]  # noqa: E731
    run = {"lcb": {"separate": fam(6, 10), "block_to_block": fam(3, 10), "mean_lt5": 0.45},
           "config": {"instructions": "paraphrase", "workers": 2}, "episodes": {"lcb": eps([1, 1, 0, 0])}}
    base = {"lcb": {"separate": fam(8, 10), "mean_lt5": 0.60}, "oracle-language": {"separate": fam(9, 10)},
            "config": {"instructions": "templated", "workers": 1}, "episodes": {"lcb": eps([1, 0, 0, 1, 1])},
            "commit": "b4se"}
    (tmp_path / "para.json").write_text(json.dumps(run))
    (tmp_path / "templ.json").write_text(json.dumps(base))
    md = write_report(tmp_path / "para.json", against=tmp_path / "templ.json")[0].read_text()
    table = md[md.index("## Against `templ.json`"):]
    assert "| LCB (z_ACT) | separate | 0.60 [" in table and "| -20 |" in table
    assert "| **mean LT5** | 0.45 | 0.60 | -15 |" in table
    assert "block to block" not in table            # only families both runs have
    assert "oracle" not in table                     # only methods both runs have
    assert "`instructions`: 'paraphrase' vs 'templated'" in table and "workers" not in table
    assert "2 of 4 shared episodes" in table and "b4se" in table
    assert "solved on them: 2 in para, 2 in templ; 1 solved only in para, 1 only in templ, exact McNemar p = 1" in table
    (tmp_path / "other.json").write_text(json.dumps({"oracle-language": {"separate": fam(1, 2)}}))
    with pytest.raises(ValueError, match="no method in both"):
        write_report(tmp_path / "para.json", against=tmp_path / "other.json")


def test_report_against_another_method_of_a_separate_run_pairs_the_same_episodes(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    eps = lambda wins: [{"family": "sort", "seed": s, "success": w} for s, w in enumerate(wins)]  # noqa: E731
    (tmp_path / "lcb.json").write_text(json.dumps({"lcb": {"sort": fam(1, 4)}, "episodes": {"lcb": eps([0, 1, 0, 0])}}))
    (tmp_path / "oracle.json").write_text(json.dumps({"oracle-language": {"sort": fam(2, 4)},
                                                      "episodes": {"oracle-language": eps([1, 1, 0, 0])}}))
    md = write_report(tmp_path / "lcb.json", against=tmp_path / "oracle.json",
                      against_method="oracle-language")[0].read_text()
    table = md[md.index("## Against `oracle.json`"):]
    assert "| LCB (z_ACT) vs language-conditioned policy alone (oracle instruction) | sort | 0.25 [" in table
    assert "| -25 |" in table
    assert "3 of 4 shared episodes (same family and seed) ended the same way; solved on them: 1 in lcb, 2 in oracle; " \
           "0 solved only in lcb, 1 only in oracle, exact McNemar p = 1; difference -25.0 points, 95 % interval " \
           "[-60.9, +27.6]" in table
    with pytest.raises(ValueError, match="'frozen-llm' is not in oracle.*oracle-language"):
        write_report(tmp_path / "lcb.json", against=tmp_path / "oracle.json", against_method="frozen-llm")


def test_mcnemar_exact_known_values():
    from lcb_ros.evaluation.stats import mcnemar_exact

    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(10, 0) == pytest.approx(2 / 2 ** 10)
    assert mcnemar_exact(3, 5) == mcnemar_exact(5, 3) == pytest.approx(2 * (1 + 8 + 28 + 56) / 256)
    assert mcnemar_exact(4, 4) == 1.0
    with pytest.raises(ValueError, match="only_first=-1"):
        mcnemar_exact(-1, 2)


def test_paired_difference_interval_known_values_and_symmetry():
    from lcb_ros.evaluation.stats import paired_difference_interval

    # Agresti-Min by hand: n = 250 + 2, d = (12 - 16) / n, se = sqrt(12 + 16 + 1 - d^2 n) / n
    lo, hi = paired_difference_interval(12, 16, 250)
    assert (lo, hi) == (pytest.approx(-0.057711, abs=1e-6), pytest.approx(0.025965, abs=1e-6))
    assert paired_difference_interval(16, 12, 250) == (pytest.approx(-hi), pytest.approx(-lo))
    lo, hi = paired_difference_interval(0, 0, 250)   # no discordant episode: still not a point
    assert lo == pytest.approx(-hi) and 0 < hi < 0.01
    assert paired_difference_interval(10, 0, 10)[1] == 1.0   # cut at the largest possible difference
    # more shared episodes with the same split of discordant ones: a narrower interval
    assert (lambda a, b: a[1] - a[0] > b[1] - b[0])(paired_difference_interval(4, 8, 50),
                                                     paired_difference_interval(8, 16, 100))
    with pytest.raises(ValueError, match="only_first=7, only_second=5, episodes=10"):
        paired_difference_interval(7, 5, 10)


def test_report_pairs_each_method_with_the_oracle_instruction_by_episode(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    eps = lambda wins: [{"family": "separate", "seed": s, "success": w} for s, w in enumerate(wins)]  # noqa: E731
    run = {"oracle-language": {"separate": fam(4, 6)}, "lcb": {"separate": fam(3, 6)},
           "episodes": {"oracle-language": eps([1, 1, 1, 1, 0, 0]), "lcb": eps([1, 0, 0, 0, 1, 0])}}
    (tmp_path / "run.json").write_text(json.dumps(run))
    md = write_report(tmp_path / "run.json")[0].read_text()
    assert "LCB (z_ACT) against the oracle instruction, paired by episode: 6 shared LT5 episodes, 1 solved " \
           "by it alone, 3 by the oracle instruction alone; exact McNemar p = 0.62; difference -33.3 points, " \
           "95 % interval [-77.0, +27.0]" in md


def test_report_of_a_run_without_lt5_families_has_no_empty_table_i(tmp_path):
    results = {"lcb": {"reasoning": FamilyResult(40, 31, 70.0).to_json(), "mean_lt5": None},
               "config": {"episodes": 40}, "commit": "abc123"}
    path = tmp_path / "reasoning.json"
    path.write_text(json.dumps(results))
    md = write_report(path)[0].read_text()
    assert "| model | reasoning |" in md and "| LCB (z_ACT) | 0.78 [" in md
    assert "block to block" not in md and "| – |" not in md


def test_report_without_oracle_pairs_each_method_with_the_first_one(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    eps = lambda wins: [{"family": "reasoning", "seed": s, "success": w} for s, w in enumerate(wins)]  # noqa: E731
    run = {"finetuned-llm": {"reasoning": fam(2, 4)}, "lcb": {"reasoning": fam(3, 4)},
           "episodes": {"finetuned-llm": eps([1, 1, 0, 0]), "lcb": eps([1, 0, 1, 1])}}
    (tmp_path / "run.json").write_text(json.dumps(run))
    md = write_report(tmp_path / "run.json")[0].read_text()
    assert "LCB (z_ACT) against policy + LLM fine-tuned to emit the instruction, paired by episode: 4 shared " \
           "episodes, 2 solved by it alone, 1 by policy + LLM fine-tuned to emit the instruction alone; " \
           "exact McNemar p = 1" in md


def _act_reliability_entry(checkpoint, act_short, general, retention, z_top1):
    return {"checkpoint": checkpoint, "actionable_requests": 108, "act_rate_short": act_short,
            "act_rate_full": float("nan") if z_top1 is None else 1.0, "full_subset": 0 if z_top1 is None else 20,
            "general_prompts": 32, "general_act_rate": general, "retention_cosine_mean": retention,
            "action_like_answers": 0.0625, "z_top1": z_top1, "z_groups": 3, "z_group_size": 8}


def test_report_with_chat_files_adds_a_row_per_planner(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    (tmp_path / "run.json").write_text(json.dumps({"lcb": {"block_to_block": fam(9, 10), "mean_lt5": 0.9}}))
    chat = tmp_path / "act_reliability_replay.json"
    # json.dumps writes NaN, as the benchmark does for a part it did not run (--chat-only)
    chat.write_text(json.dumps({"benchmark": "act_reliability", "commit": "def4567890abc", "data": "heldout",
                                "main": _act_reliability_entry("runs/full", 0.991, 0.0, 0.738, 0.917),
                                "compare": _act_reliability_entry("runs/noreplay", float("nan"), 0.094, 0.573, None)}))
    md = write_report(tmp_path / "run.json", chat=[chat])[0].read_text()
    assert "## Chat: `<ACT>` reliability and retention" in md
    full = next(line for line in md.splitlines() if line.startswith("| `runs/full`"))
    assert "0.991 (108)" in full and "0.000 (32)" in full and "0.738" in full and "0.917 (3 groups of 8)" in full
    no_replay = next(line for line in md.splitlines() if line.startswith("| `runs/noreplay`"))
    cells = [c.strip() for c in no_replay.strip("|").split("|")]
    assert cells[2] == "–" and cells[3] == "–" and cells[4] == "0.094 (32)" and cells[5] == "0.573" and cells[7] == "–"
    assert "def4567890" in md


def test_report_refuses_a_chat_file_of_another_kind(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    (tmp_path / "run.json").write_text(json.dumps({"lcb": {"block_to_block": fam(9, 10)}}))
    (tmp_path / "latency.json").write_text(json.dumps({"benchmark": "planner_latency"}))
    with pytest.raises(ValueError, match="latency.json.*'planner_latency'"):
        write_report(tmp_path / "run.json", chat=[tmp_path / "latency.json"])
    assert not (tmp_path / "run.md").exists()


def test_report_says_how_long_each_method_took(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    results = {"oracle-language": {"block_to_block": fam(9, 10), "throughput": {
                   "episodes_per_minute": 90.17, "sim_time_over_wall_time": 13.87, "wall_seconds": 53.2}},
               "lcb": {"block_to_block": fam(8, 10), "throughput": {
                   "episodes_per_minute": 40.01, "sim_time_over_wall_time": 11.41, "wall_seconds": 120.0}}}
    (tmp_path / "run.json").write_text(json.dumps(results))
    md = write_report(tmp_path / "run.json")[0].read_text()
    assert "| language-conditioned policy alone (oracle instruction) | 0.9 min | 90.2 | 13.9× |" in md
    assert "| LCB (z_ACT) | 2.0 min | 40.0 | 11.4× |" in md
    assert "Wall time of the run: 2.9 min" in md


def test_report_says_how_far_long_horizon_episodes_got_and_how_many_lost_a_block(tmp_path):
    fam = lambda k, n: FamilyResult(n, k, 50.0).to_json()  # noqa: E731
    ep = lambda seed, ok, done, lost, of=8: {"family": "sort", "seed": seed, "success": ok,  # noqa: E731
                                             "subgoals_done": done, "subgoals": of, "blocks_stranded": lost}
    lt = {"family": "separate", "seed": 9, "success": True, "subgoals_done": 1, "subgoals": 1, "blocks_stranded": 0}
    results = {"oracle-language": {"sort": fam(1, 3), "separate": fam(1, 1)},
               "lcb": {"sort": fam(0, 3)},
               "episodes": {"oracle-language": [ep(1, True, 4, 0, of=4), ep(2, False, 3, 1), ep(3, False, 7, 0), lt],
                            "lcb": [ep(1, False, 2, 2), ep(2, False, 1, 0), {k: v for k, v in ep(3, False, 0, 0).items()
                                                                           if k != "blocks_stranded"}]}}
    (tmp_path / "run.json").write_text(json.dumps(results))
    md = write_report(tmp_path / "run.json")[0].read_text()
    assert "| language-conditioned policy alone (oracle instruction) | sort | 14 of 20 (0.70) | 1 of 3 | 1 |" in md
    assert "| LCB (z_ACT) | sort | 3 of 24 (0.12) | – | – |" in md   # an older file without the count
    assert "| separate |" not in md.split("sub-goals held")[1]     # one sub-goal: not a long-horizon row


def test_a_result_names_its_commit_and_says_when_the_code_it_ran_was_uncommitted(tmp_path):
    import subprocess

    from lcb_ros.evaluation.evaluate import git_commit

    def git(*args):
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True,
                       capture_output=True)

    (tmp_path / "lcb_ros").mkdir()
    (tmp_path / "lcb_ros" / "runner.py").write_text("radius = 0.0\n")
    (tmp_path / "notes.md").write_text("draft\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "first")
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=tmp_path, capture_output=True,
                         text=True).stdout.strip()
    assert git_commit(tmp_path / "lcb_ros") == sha
    (tmp_path / "notes.md").write_text("edited\n")       # not code an episode runs
    assert git_commit(tmp_path / "lcb_ros") == sha
    (tmp_path / "lcb_ros" / "runner.py").write_text("radius = 0.04\n")
    assert git_commit(tmp_path / "lcb_ros") == sha + "+dirty"


def test_an_oracle_read_at_the_planner_rate_says_when_it_was_also_read_on_arrival_at_a_goal():
    from lcb_ros.evaluation.report import method_label

    config = {"oracle_rate": "replan", "replan_every": 40}
    assert method_label("oracle-language", {"config": config}).endswith("(oracle instruction every 40 steps)")
    assert method_label("oracle-language", {"config": dict(config, replan_on_goal=True)}).endswith(
        "(oracle instruction every 40 steps and when the policy reaches its goal)")
    assert method_label("oracle-language", {"config": {"oracle_rate": "step"}}) != method_label(
        "oracle-language", {"config": config})
