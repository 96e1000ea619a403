"""`lcb train recipe`: a chain of commands picked up where it stopped, and refused when it changed."""
import json

import pytest

from lcb_ros.training.recipe import load_recipe, plan, run_recipe


def write_recipe(tmp_path, stages, name="r.json"):
    path = tmp_path / name
    path.write_text(json.dumps({"about": "test", "stages": stages}))
    return path


def train(name, steps, init="{checkpoints}/x/planner"):
    return {"name": name, "command": ["train", "lcb", "--data", "{out}/data", "--init", init,
                                      "--steps", str(steps), "--out", "{out}/" + name]}


DATA = {"name": "data", "command": ["data", "generate", "--family", "sort", "--out", "{out}/data"]}


def save_steps(out, name, step):
    state = out / name / "train_state"
    state.mkdir(parents=True, exist_ok=True)
    (state / "state.json").write_text(json.dumps({"step": step}))


def test_a_stopped_chain_runs_only_what_is_left(tmp_path):
    out = tmp_path / "out"
    stages = load_recipe(write_recipe(tmp_path, [DATA, train("A", 10), train("B", 8, "{out}/A/planner")]),
                         out, checkpoints="/ck")
    assert stages[1].command[5] == "/ck/x/planner" and stages[2].command[5] == f"{out}/A/planner"
    ran = []

    def fake_run(args):   # stage A finishes, stage B is stopped after saving 4 of its 8 steps
        ran.append(args)
        name = args[args.index("--out") + 1].rsplit("/", 1)[-1]
        if name == "A":
            save_steps(out, "A", 10)
            return 0
        if name == "B":
            save_steps(out, "B", 4)
            return 130
        return 0

    assert run_recipe(stages, out, run=fake_run, say=lambda _: None) == 130
    assert [a[:2] for a in ran] == [["data", "generate"], ["train", "lcb"], ["train", "lcb"]]
    assert "--resume" not in ran[2]

    ran.clear()
    assert run_recipe(stages, out, run=lambda a: ran.append(a) or 0, say=lambda _: None) == 0
    # the data stage resumes by itself, A is done, B goes on from its checkpoint
    assert [a[:2] for a in ran] == [["data", "generate"], ["train", "lcb"]]
    assert ran[1][-1] == "--resume" and ran[1][ran[1].index("--out") + 1] == f"{out}/B"
    assert [action for _, action, _ in plan(stages)][1:] == ["done (10 of 10 steps)", "resume at step 4 of 8"]


def test_a_changed_stage_is_refused_naming_it_and_the_change(tmp_path):
    out = tmp_path / "out"
    first = load_recipe(write_recipe(tmp_path, [train("A", 10)]), out, checkpoints="/ck")
    assert run_recipe(first, out, run=lambda a: 1, say=lambda _: None) == 1   # recorded, then failed
    # the same recipe from another checkout: the shipped checkpoints' path is not an edit
    elsewhere = load_recipe(write_recipe(tmp_path, [train("A", 10)]), out, checkpoints="/other/ck")
    assert run_recipe(elsewhere, out, run=lambda a: 0, say=lambda _: None) == 0
    changed = load_recipe(write_recipe(tmp_path, [train("A", 12)]), out, checkpoints="/ck")
    with pytest.raises(ValueError, match=r"\['A'\].*10 -> 12"):
        run_recipe(changed, out, run=lambda a: 0, say=lambda _: None)


@pytest.mark.parametrize("stages, message", [
    ([{"name": "x", "command": ["sim", "oracle", "--family", "sort"]}], "'sim oracle' cannot be resumed"),
    ([{"name": "x", "command": ["eval", "--methods", "lcb"]}], "an eval stage needs --json"),
    ([{"name": "x", "link": {"dir": "{out}/ck", "parts": {}}}], "'link' needs"),
    ([{"name": "x", "command": ["train", "lcb", "--out", "{out}/x"]}], "must give --out and --steps"),
    ([{"name": "x", "command": ["train", "policy", "--steps", "9"]}], "must give --out and --steps"),
    ([{"name": "x", "command": ["train", "policy", "--steps", "9", "--max-minutes", "50", "--out", "{out}/x"]}],
     "gives --max-minutes 50: a time cap anneals the schedule by the machine's speed"),
    ([{"name": "x", "command": ["data", "generate", "--out", "{outdir}"]}], r"unknown placeholders \['outdir'\]"),
    ([DATA, DATA], "unique non-empty 'name', got 'data'"),
    ([], "non-empty list under 'stages'"),
    (None, r"neither a file nor a shipped recipe's name \['default_policy', 'sort_planner_r27'\]"),
])
def test_bad_recipes_are_refused_naming_the_value(tmp_path, stages, message):
    with pytest.raises(ValueError, match=message):
        path = tmp_path / "missing.json" if stages is None else write_recipe(tmp_path, stages)
        load_recipe(path, tmp_path / "out", checkpoints="/ck")


def test_the_shipped_recipe_loads_by_name_and_chains_each_run_from_the_last(tmp_path):
    stages = load_recipe("sort_planner_r27", tmp_path)
    runs = [s for s in stages if s.kind == ("train", "lcb")]
    assert [s.name for s in runs] == ["R22", "R23", "R24", "R25", "R26", "R27"]
    for before, after in zip(runs, runs[1:]):
        assert after.option("--init") == f"{tmp_path}/{before.name}/planner"
    from pathlib import Path
    assert Path(runs[0].option("--init"), "config.json").is_file()   # the reasoning candidate, shipped
    assert Path(runs[0].option("--policy"), "config.json").is_file()
    assert json.loads(runs[-1].option("--planner"))["sort_previous_step"] is False
    evals = [s for s in stages if s.kind == ("eval",)]
    assert evals and all(s.option("--checkpoint") == f"{tmp_path}/ck" for s in evals)
    (link,) = [s for s in stages if s.kind == ("link",)]
    assert f"planner={tmp_path}/R27/planner" in link.command


def test_sigterm_to_the_recipe_stops_the_stage_it_is_running(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    pid_file = tmp_path / "stage.pid"
    stage = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(120)"
    recipe = subprocess.Popen([sys.executable, "-c", "import sys; from lcb_ros.training.recipe import run_child; "
                               f"sys.exit(run_child(['-c', {stage!r}], program=(sys.executable,)))"])
    deadline = time.monotonic() + 60
    while not (pid_file.is_file() and pid_file.read_text()) and time.monotonic() < deadline:
        time.sleep(0.1)
    stage_pid = int(pid_file.read_text())
    recipe.send_signal(signal.SIGTERM)
    assert recipe.wait(timeout=30) == 128 + signal.SIGTERM   # the stage's end, as a shell reports it
    with pytest.raises(ProcessLookupError):
        os.kill(stage_pid, 0)


def test_an_evaluation_is_skipped_once_written_and_resumed_from_its_journal(tmp_path):
    out = tmp_path / "out"
    stages = load_recipe(write_recipe(tmp_path, [
        {"name": "ck", "link": {"dir": "{out}/ck", "parts": {"planner": "{out}/A/planner", "policy": "{checkpoints}/p"}}},
        {"name": "sort", "command": ["eval", "--families", "sort", "--checkpoint", "{out}/ck",
                                     "--json", "{out}/sort.json"]}]), out, checkpoints=tmp_path / "ck_shipped")
    for target in (out / "A" / "planner", tmp_path / "ck_shipped" / "p"):
        target.mkdir(parents=True)
    ran = []
    assert run_recipe(stages, out, run=lambda a: ran.append(a) or 130, say=lambda _: None) == 130
    assert (out / "ck" / "planner").resolve() == (out / "A" / "planner").resolve()
    assert (out / "ck" / "policy").resolve() == (tmp_path / "ck_shipped" / "p").resolve()
    assert ran == [stages[1].command]
    (out / "sort.json.episodes.jsonl").write_text("{}\n")   # what a stopped `lcb eval --json` leaves
    assert plan(stages)[1][2] == [*stages[1].command, "--resume"]
    (out / "sort.json").write_text("{}")
    ran.clear()
    assert run_recipe(stages, out, run=lambda a: ran.append(a) or 0, say=lambda _: None) == 0
    assert ran == []   # links already right, results written


def test_a_link_stage_never_replaces_what_is_there(tmp_path):
    out = tmp_path / "out"
    (out / "ck" / "planner").mkdir(parents=True)   # a real directory, not the recipe's link
    (tmp_path / "A").mkdir()
    stages = load_recipe(write_recipe(tmp_path, [
        {"name": "ck", "link": {"dir": "{out}/ck", "parts": {"planner": str(tmp_path / "A")}}}]), out, checkpoints="/ck")
    with pytest.raises(ValueError, match="is already there and is not a link"):
        run_recipe(stages, out, run=lambda a: 0, say=lambda _: None)
    assert (out / "ck" / "planner").is_dir() and not (out / "ck" / "planner").is_symlink()


def test_a_run_counts_as_done_by_its_own_finished_mark(tmp_path):
    out = tmp_path / "out"
    stages = load_recipe(write_recipe(tmp_path, [train("A", 10), train("B", 10)]), out, checkpoints="/ck")
    for name, step, finished in (("A", 10, False), ("B", 6, True)):
        save_steps(out, name, step)
        (out / name / "planner").mkdir()
        (out / name / "planner" / "training.json").write_text(json.dumps({"step": step, "finished": finished}))
    # A saved all its steps but was stopped before its closing refit; B ended at its --max-minutes
    assert [action for _, action, _ in plan(stages)] == ["resume at step 10 of 10", "done (6 of 10 steps)"]


def test_a_second_run_into_the_same_directory_is_refused_while_the_first_runs(tmp_path):
    import os

    from lcb_ros.training.recipe import hold_directory

    first = hold_directory(tmp_path)
    with pytest.raises(ValueError, match=rf"another `lcb train recipe` \(pid {os.getpid()}\) is running"):
        hold_directory(tmp_path)
    first.close()   # the first run ended (the kernel drops the lock however a process ends)
    hold_directory(tmp_path).close()


def test_a_stage_keeps_the_directory_locked_while_it_runs(tmp_path):
    import sys
    import threading
    import time

    from lcb_ros.training.recipe import hold_directory, run_child

    lock = hold_directory(tmp_path)
    release, seen = tmp_path / "release", []
    stage = f"import pathlib, time\nwhile not pathlib.Path({str(release)!r}).exists(): time.sleep(0.05)"

    def meanwhile():   # the recipe process is gone (its handle closed); its stage is not
        time.sleep(0.5)
        lock.close()
        try:
            hold_directory(tmp_path).close()
            seen.append("taken")
        except ValueError as exc:
            seen.append(str(exc))
        release.touch()

    thread = threading.Thread(target=meanwhile)
    thread.start()
    assert run_child(["-c", stage], program=(sys.executable,), pass_fds=(lock.fileno(),)) == 0
    thread.join()
    assert seen and seen[0].startswith("another `lcb train recipe`")
    hold_directory(tmp_path).close()   # the stage ended: the directory is free


def test_a_stopped_policy_run_starts_again_and_the_quick_stages_always_run(tmp_path):
    out = tmp_path / "out"
    policy = {"name": "P", "command": ["train", "policy", "--data", "{out}/data", "--steps", "9", "--out", "{out}/P"]}
    refit = {"name": "C", "command": ["train", "controller", "--policy", "{out}/P", "--steps", "5", "--out", "{out}/C"]}
    box = {"name": "B", "command": ["train", "configure-policy", "--policy", "{out}/C", "--out", "{out}/B",
                                    "--set", "goal_box=[[0.2,0.55],[-0.25,0.25]]"]}
    stages = load_recipe(write_recipe(tmp_path, [policy, refit, box]), out, checkpoints="/ck")
    ran = []

    def stopped_policy_run(args):   # P saves a checkpoint and its optimiser state, then is stopped
        ran.append(args)
        save_steps(out, "P", 4)
        return 130

    assert run_recipe(stages, out, run=stopped_policy_run, say=lambda _: None) == 130
    # its DAgger episodes were not kept: the rerun starts from step 0, never --resume
    assert [action for _, action, _ in plan(stages)][0] == "run 9 steps from the start"
    assert plan(stages)[0][2] == stages[0].command
    (out / "P" / "summary.json").write_text(json.dumps({"steps": 9}))   # what a finished run writes last
    ran.clear()
    assert run_recipe(stages, out, run=lambda a: ran.append(a) or 0, say=lambda _: None) == 0
    assert [a[:2] for a in ran] == [["train", "controller"], ["train", "configure-policy"]]
    ran.clear()
    assert run_recipe(stages, out, run=lambda a: ran.append(a) or 0, say=lambda _: None) == 0
    assert len(ran) == 2   # seconds each, the same weights from the same input: run again, not trusted


def test_the_shipped_policy_recipe_is_the_model_cards_chain(tmp_path):
    stages = {s.name: s for s in load_recipe("default_policy", tmp_path)}
    stage1, refit = stages["stage1"], stages["controller"]
    assert stage1.option("--steps") == "14000" and stage1.option("--seed") == "0"
    assert stage1.option("--max-minutes") is None
    data = [f"{tmp_path}/data/clean", f"{tmp_path}/data/dart"]
    assert [stages["data_clean"].option("--out"), stages["data_dart"].option("--out")] == data
    assert stages["data_dart"].option("--action-noise") == "0.01"
    sets = stage1.command[stage1.command.index("--set") + 1:stage1.command.index("--out")]
    # what the shipped policy's config has that PolicyConfig's defaults do not (goal box and radius aside)
    import dataclasses

    from lcb_ros.policy import DEFAULT_CHECKPOINT, PolicyConfig
    shipped = json.loads((DEFAULT_CHECKPOINT / "config.json").read_text())
    default = json.loads(json.dumps(dataclasses.asdict(PolicyConfig())))
    differs = {k for k in shipped if k not in ("notes", "goal_box", "goal_reached_radius") and shipped[k] != default[k]}
    assert {s.split("=")[0] for s in sets} == differs
    assert refit.option("--policy") == stage1.option("--out")
    assert stages["goal_box"].option("--policy") == refit.option("--out")
    assert stages["goal_reached"].option("--policy") == stages["goal_box"].option("--out")
    for stage, key in ((stages["goal_box"], "goal_box"), (stages["goal_reached"], "goal_reached_radius")):
        name, value = stage.option("--set").split("=", 1)
        assert name == key and json.loads(value) == shipped[key]
    assert f"policy={tmp_path}/policy" in stages["ck"].command
    assert stages["eval_lt5_50"].option("--checkpoint") == f"{tmp_path}/ck"
